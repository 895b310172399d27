"""A policy is the paper's settings plus an ordered list of rules; a preset is a named policy.

``paper`` is the published policy (no rules, the constants of the authors' code); ``improved`` (the
default) adds the departures of ``rules.py`` and a few changed constants. Rules are consulted in list
order, so where two have an opinion at the same decision point the earlier one wins (a turn toward the
object before a retake of a line that touched nothing).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from enum import StrEnum
from typing import Any

from edgetrace.services.coordinator import rules as r
from edgetrace.services.coordinator.settings import PolicySettings
from edgetrace.shared.errors import ConfigError


class PresetName(StrEnum):
    PAPER = "paper"
    IMPROVED = "improved"


DEFAULT_PRESET = PresetName.IMPROVED


@dataclass(frozen=True)
class Policy:
    """What the decision core runs: settings, rules, and the preset they came from."""

    settings: PolicySettings
    rules: tuple[r.Rule, ...] = ()
    preset: str = PresetName.PAPER

    def rule(self, kind: type[r.Rule]) -> r.Rule | None:
        return next((rule for rule in self.rules if isinstance(rule, kind)), None)

    def replace(self, **changes: Any) -> Policy:
        """The same rules with some settings changed (ConfigError if one is not a setting or is bad)."""
        return Policy(self.settings.replace(**changes), self.rules, self.preset)

    def as_dict(self) -> dict[str, Any]:
        """Flat settings, the preset's name and the rules with their parameters (saved in run records)."""
        return {"preset": str(self.preset), **self.settings.as_dict(),
                "rules": [rule.as_dict() for rule in self.rules]}

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> Policy:
        """Rebuild from ``as_dict`` output; a missing ``rules`` list means the preset's own."""
        fixed = dict(values)
        name = fixed.pop("preset", PresetName.PAPER)
        listed = fixed.pop("rules", None)
        base = preset(name)
        rules = base.rules if listed is None else tuple(r.rule_from_dict(v) for v in _rule_list(listed))
        settings = PolicySettings.from_dict({**base.settings.as_dict(), **fixed})
        return cls(settings, rules, base.preset)


def _rule_list(listed: object) -> list[dict[str, Any]]:
    if not isinstance(listed, list) or not all(isinstance(v, dict) for v in listed):
        raise ConfigError(f"rules must be a list of {{'rule': name, ...}} maps; got {listed!r} instead")
    return listed


def _improved() -> Policy:
    rules = (r.MeasureNoise(taps=3), r.FeelCheck(cross_below=8.0, give_up=3.0),
             r.CornerStart(below=0.44, early_steps=6, early_lines=2, asides_mm=(10.0, 15.0, 20.0, 25.0),
                           straight_mm=1.0, retakes=2, start_mm=15.0),
             r.ContactGate(fraction=0.1, inner_coverage=0.2),
             r.TurnRecovery(turns=2, turn_deg=45.0, grazing_fraction=0.45),
             r.RetakeUnbracketed(times=2, halve_from=7), r.EnergyLabels(from_step=7, retakes=2),
             r.SkipExplained(),
             r.ArcExploration(max_turn_deg=30.0),
             r.RealignStart(), r.AdaptiveTolerance(sd=2.0, most_mm=5.0), r.LostEdge(steps=4, window=10))
    return Policy(PolicySettings(triangle_leg_mm=3.0, corrections=2), rules, PresetName.IMPROVED)


PRESETS = {PresetName.PAPER: lambda: Policy(PolicySettings(), (), PresetName.PAPER),
           PresetName.IMPROVED: _improved}


def preset(name: str, **overrides: Any) -> Policy:
    """The named preset, with some settings changed; an unknown name lists the known ones."""
    try:
        key = PresetName(name)
    except ValueError:
        known = [str(p) for p in PresetName]
        raise ConfigError(f"preset must be one of {known}; got {name!r} instead") from None
    policy = PRESETS[key]()
    return policy.replace(**overrides) if overrides else policy
