# One image for every Python service of compose.yaml (the command picks the service).
# It runs as uid 10001 with the code read-only: HOME and MPLCONFIGDIR point into /tmp (a tmpfs under
# compose), results and models go to the volumes /data/results and /data/models (docs/compose.md).
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    OMP_NUM_THREADS=1 \
    OPENBLAS_NUM_THREADS=1 \
    MKL_NUM_THREADS=1 \
    HOME=/tmp \
    MPLCONFIGDIR=/tmp/matplotlib

RUN groupadd --system --gid 10001 edgetrace \
 && useradd --system --uid 10001 --gid edgetrace --home-dir /tmp --no-create-home --shell /usr/sbin/nologin edgetrace \
 && mkdir -p /data/models /data/results \
 && chown -R edgetrace:edgetrace /data

WORKDIR /app

# dependencies first, so code changes do not reinstall them
COPY pyproject.toml constraints.txt README.md ./
RUN python -c "import tomllib; print('\\n'.join(tomllib.load(open('pyproject.toml', 'rb'))['project']['dependencies']))" \
    > /tmp/requirements.txt
RUN pip install -c constraints.txt -r /tmp/requirements.txt

# the code installs as one package, edgetrace (edgetrace/ maps the four folders; compose.yaml and
# deploy/zenoh/router.json5 ship inside it); the check runs from / so it sees the installed copy
COPY edgetrace ./edgetrace
COPY shared ./shared
COPY services ./services
COPY sim ./sim
COPY experiments ./experiments
COPY compose.yaml ./
COPY deploy/zenoh/router.json5 ./deploy/zenoh/
RUN pip install --no-deps -c constraints.txt . \
 && cd / && python -c "import edgetrace.shared, edgetrace.services, edgetrace.sim, edgetrace.experiments" \
 && cd /app && rm -rf build *.egg-info

USER edgetrace
VOLUME ["/data/models", "/data/results"]
CMD ["edgetrace", "--help"]
