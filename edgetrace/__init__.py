"""edgetrace: tactile contour following with an online GP-LVM, as zenoh microservices.

The distribution installs this one package; the checkout's top-level folders are its subpackages
(``edgetrace.shared``, ``edgetrace.services``, ``edgetrace.sim``, ``edgetrace.experiments``: symlinks here,
mapped by pyproject.toml's package-dir in a wheel). compose.yaml and deploy/zenoh/router.json5 ship
inside it too, for ``edgetrace up`` and ``edgetrace secure`` from an installed copy.
"""

__version__ = "0.1.0"
