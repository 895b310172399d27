"""The campaign's table of tried / survived / lost, and its two files: REPORT.md and results.json."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path


@dataclass(frozen=True)
class Row:
    """One line of the table: a part of the campaign (``section``: fuzz, kill, file) and how it went."""

    section: str
    what: str
    tried: int
    survived: int
    lost: int
    note: str = ""


def totals(rows: list[Row]) -> dict[str, dict[str, int]]:
    """tried / survived / lost summed per section."""
    out: dict[str, dict[str, int]] = {}
    for r in rows:
        t = out.setdefault(r.section, {"tried": 0, "survived": 0, "lost": 0})
        t["tried"] += r.tried
        t["survived"] += r.survived
        t["lost"] += r.lost
    return out


def summary(rows: list[Row]) -> str:
    """The short table: one line per section and the total."""
    lines = ["| part | tried | survived | lost |", "|---|---:|---:|---:|"]
    all_t = {"tried": 0, "survived": 0, "lost": 0}
    for section, t in totals(rows).items():
        lines.append(f"| {section} | {t['tried']} | {t['survived']} | {t['lost']} |")
        for k in all_t:
            all_t[k] += t[k]
    lines.append(f"| **total** | **{all_t['tried']}** | **{all_t['survived']}** | **{all_t['lost']}** |")
    return "\n".join(lines)


def detail(rows: list[Row]) -> str:
    """Every row, with its note."""
    lines = ["| part | what | tried | survived | lost | note |", "|---|---|---:|---:|---:|---|"]
    lines += [f"| {r.section} | {r.what} | {r.tried} | {r.survived} | {r.lost} | {r.note.replace('|', '/')} |"
              for r in rows]
    return "\n".join(lines)


def failed(rows: list[Row]) -> bool:
    """True if anything was lost or did not survive."""
    return any(r.lost or r.survived < r.tried for r in rows)


def write(rows: list[Row], out: Path, command: str, wall_s: float, settings: dict[str, object]) -> None:
    """results.json (every row, the settings, the totals) and REPORT.md (the tables)."""
    out.mkdir(parents=True, exist_ok=True)
    doc = {"command": command, "wall_s": round(wall_s, 1), "settings": settings, "totals": totals(rows),
           "ok": not failed(rows), "rows": [asdict(r) for r in rows]}
    (out / "results.json").write_text(json.dumps(doc, indent=1) + "\n")
    verdict = "nothing lost" if not failed(rows) else "SOMETHING WAS LOST (see the rows with lost > 0)"
    text = (f"# Chaos campaign\n\n`{command}` — {wall_s:.0f} s wall, {verdict}.\n\n"
            f"Settings: {json.dumps(settings)}\n\n## Summary\n\n{summary(rows)}\n\n## Every part\n\n"
            f"{detail(rows)}\n")
    (out / "REPORT.md").write_text(text)
