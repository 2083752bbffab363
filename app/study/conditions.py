"""Conditions with more factors than the algorithm: a study file's ``[factors]``, the conditions
they make and the names those conditions go by.

A condition is a combination of an algorithm, a team size, a clutter level and a video length.
Without a ``[factors]`` table every condition is one algorithm, shown with the study-wide ``n_agents``, ``[video] clutter`` and ``[video]
seconds`` (today's studies, whose conditions are named by their algorithm alone). A ``[factors]``
table lists two or more levels of any of ``n_agents``, ``clutter`` and ``seconds``; the
conditions are then every combination of an algorithm of ``conditions`` with one level of each
listed factor (a full factorial design)::

    conditions = ["scripted_pd", "ours"]
    [factors]
    clutter = ["none", "high"]          # 2 algorithms x 2 clutter levels = 4 conditions

A factor listed in ``[factors]`` is not also set study-wide (``n_agents``, ``[video] clutter``,
``[video] seconds``); those that are not listed keep the study-wide value for every condition.
Each condition is named by its algorithm and its levels of the listed factors, in the order
n_agents, clutter, seconds, joined by ``/``: ``ours/12-agents``, ``ours/high-clutter``,
``ours/no-clutter/10s`` (``condition_specs``). The name is what the database, the monitor and
every export call the condition; the exports add its algorithm, n_agents, clutter and seconds
in columns of their own.

``mode`` (``watch`` or ``probe``) is a factor too (``[factors] mode = ["watch", "probe"]``, named
last: ``ours/probe``), or study-wide (``mode = "probe"``). It changes how a trial is shown, not
its episodes: a probe condition runs live the episodes its watch twin's videos show (the stimulus
set's condition named without the mode, ``ConditionSpec.video``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

__all__ = ["FACTORS", "ClutterLevel", "ConditionSpec", "Factors", "StrictModel", "TrialMode",
           "condition_name"]

FACTORS = ("n_agents", "clutter", "seconds", "mode")
ClutterLevel = Literal["none", "medium", "high"]
TrialMode = Literal["watch", "probe"]
"""``watch``: the videos (the paper's trials); ``probe``: the team runs live on the server and the
participant pushes it with a probe disc (``app.probe``)."""


class StrictModel(BaseModel):
    """A part of a study file: unknown keys are errors, and a checked value does not change."""

    model_config = ConfigDict(extra="forbid", frozen=True)


@dataclass(frozen=True)
class ConditionSpec:
    """One condition: what its videos show (see the module docstring)."""

    name: str
    algorithm: str
    n_agents: int
    clutter: str
    seconds: float
    mode: str = "watch"
    # The name of the stimulus set's condition whose episodes this one uses: the name without
    # the mode (a probe condition runs the same episodes live that its watch twin shows).
    video_name: str = ""

    def as_dict(self) -> dict[str, Any]:
        out = {"name": self.name, "algorithm": self.algorithm, "n_agents": self.n_agents,
               "clutter": self.clutter, "seconds": float(self.seconds)}
        if self.mode != "watch":  # watch conditions keep the dicts (and fingerprints) they had
            out["mode"] = self.mode
            out["video_name"] = self.video_name or self.name
        return out

    @property
    def video(self) -> ConditionSpec:
        """The condition of the stimulus set that holds this one's episodes (mode left out)."""
        return ConditionSpec(self.video_name or self.name, self.algorithm, self.n_agents,
                             self.clutter, self.seconds)

    @staticmethod
    def from_dict(raw: dict[str, Any]) -> ConditionSpec:
        return ConditionSpec(name=str(raw["name"]), algorithm=str(raw["algorithm"]),
                             n_agents=int(raw["n_agents"]), clutter=str(raw["clutter"]),
                             seconds=float(raw["seconds"]), mode=str(raw.get("mode", "watch")),
                             video_name=str(raw.get("video_name", "")))


_CLUTTER_WORD = {"none": "no-clutter", "medium": "medium-clutter", "high": "high-clutter"}


def condition_name(algorithm: str, levels: dict[str, Any]) -> str:
    """A condition's name: the algorithm, then each varied factor's level (``levels`` holds only
    the factors that vary), e.g. ``ours/12-agents/high-clutter/10s``."""
    parts = [algorithm]
    if "n_agents" in levels:
        parts.append(f"{int(levels['n_agents'])}-agents")
    if "clutter" in levels:
        parts.append(_CLUTTER_WORD[levels["clutter"]])
    if "seconds" in levels:
        parts.append(f"{float(levels['seconds']):g}s")
    if "mode" in levels:
        parts.append(str(levels["mode"]))
    return "/".join(parts)


def _distinct_levels(name: str, values: tuple[Any, ...] | None) -> tuple[Any, ...] | None:
    if values is None:
        return None
    if len(values) < 2:
        raise ValueError(f"a factor needs at least two levels (one level is a study-wide "
                         f"setting: set {'' if name in ('n_agents', 'mode') else '[video] '}{name} instead)")
    seen: set[Any] = set()
    for value in values:
        if value in seen:
            raise ValueError(f"{value!r} is listed twice: two conditions would be identical")
        seen.add(value)
    return values


class Factors(StrictModel):
    """Factors crossed with the algorithms; each lists two or more levels (None: not varied)."""

    n_agents: tuple[Annotated[int, Field(ge=2, le=20)], ...] | None = None
    clutter: tuple[ClutterLevel, ...] | None = None
    seconds: tuple[Annotated[float, Field(gt=0, le=60)], ...] | None = None
    mode: tuple[TrialMode, ...] | None = None

    @model_validator(mode="before")
    @classmethod
    def _known(cls, data: Any) -> Any:
        if isinstance(data, dict):
            unknown = sorted(set(data) - set(FACTORS))
            if unknown:
                raise ValueError(
                    f"unknown factor {', '.join(map(repr, unknown))}; the factors a condition can "
                    f"vary are {', '.join(FACTORS)} (the algorithms are the conditions list)")
        return data

    @field_validator("n_agents", "clutter", "seconds", "mode")
    @classmethod
    def _levels(cls, value: tuple[Any, ...] | None, info: Any) -> tuple[Any, ...] | None:
        value = _distinct_levels(info.field_name, value)
        if info.field_name == "seconds" and value is not None:
            names = [f"{float(v):g}" for v in value]
            if len(set(names)) != len(names):
                raise ValueError(f"levels {list(value)} are too close: two conditions would have "
                                 f"the same name ({', '.join(n + 's' for n in names)})")
        return value

    @property
    def varied(self) -> dict[str, tuple[Any, ...]]:
        """The listed factors and their levels, in the order n_agents, clutter, seconds, mode."""
        return {f: getattr(self, f) for f in FACTORS if getattr(self, f) is not None}

    @property
    def combinations(self) -> int:
        return math.prod(len(v) for v in self.varied.values())
