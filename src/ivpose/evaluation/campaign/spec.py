"""Campaign specs: scenarios (and dataset folders) x seeds x parameter grids -> tasks.

A spec is YAML (``yaml.safe_load``), validated into a :class:`CampaignSpec`
with errors naming the file, the key and the likely cause; ``quick_spec`` is
the command line's file-free form. :meth:`CampaignSpec.tasks` expands it into
:class:`Task` objects whose id is the hash of their :class:`TaskParams`.
"""

from __future__ import annotations

import dataclasses
import difflib
import hashlib
import itertools
import json
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import yaml

from ivpose.io.dataset import load_dataset, to_builtin
from ivpose.model.flight import Dataset
from ivpose.sim.simulate import CAMERAS, SCENARIOS, simulate

if TYPE_CHECKING:  # pragma: no cover
    from ivpose.estimation.estimator import EstimatorConfig

#: Default paving precision ``(x_m, y_m, yaw_deg)`` (``EstimatorConfig.eps``).
DEFAULT_EPS = (0.02, 0.02, 0.5)
#: Grid keys of a spec, in task-parameter order; the first five shape the simulated flight.
GRID_KEYS = (
    "duration",
    "pixel_bound",
    "altitude_bound",
    "camera",
    "n_landmarks",
    "eps",
    "fault_policy",
)
SIMULATOR_KEYS = GRID_KEYS[:5]
TOP_KEYS = ("name", "scenarios", "datasets", "seeds", "grid", "baselines", "keep_datasets")


class CampaignSpecError(ValueError):
    """A campaign spec that cannot be run (the message names the file and key)."""


# ----------------------------------------------------------------------------
# Tasks
# ----------------------------------------------------------------------------


@dataclass(frozen=True)
class TaskParams:
    """Everything that determines one task's result (its id is their hash).

    ``None`` means the simulator's or the dataset's own value: ``duration``
    the whole 77 s flight, ``pixel_bound`` 4.5 px, ``altitude_bound`` 1 mm,
    ``camera`` and ``n_landmarks`` the scenario's.
    """

    scenario: str | None  # simulator scenario, or None for a dataset folder
    dataset: str | None  # absolute dataset folder, or None when simulated
    seed: int | None
    duration: float | None
    pixel_bound: float | None
    altitude_bound: float | None
    camera: str | None
    n_landmarks: int | None
    eps: tuple[float, float, float]  # x (m), y (m), yaw (deg)
    fault_policy: str
    baselines: bool

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready parameters (what ``summary.json`` stores and resume compares)."""
        return to_builtin(dataclasses.asdict(self))

    @property
    def task_id(self) -> str:
        """16 hex digits of the SHA-256 of the canonical JSON of the parameters."""
        text = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def config(self) -> EstimatorConfig:
        """The estimator settings of the task."""
        from ivpose.estimation.estimator import EstimatorConfig
        from ivpose.sets.paving import DEFAULT_EPS as EPS6

        eps = EPS6.copy()
        eps[0], eps[1], eps[5] = self.eps[0], self.eps[1], math.radians(self.eps[2])
        return EstimatorConfig(eps=eps, fault_policy=self.fault_policy)

    def flight(self) -> Dataset:
        """Simulate the flight, or read the dataset folder (ground truth included)."""
        if self.dataset is not None:
            return load_dataset(self.dataset)
        return simulate(
            self.scenario,
            seed=self.seed,
            altitude_bound=self.altitude_bound,
            duration=self.duration,
            pixel_bound=self.pixel_bound,
            camera=self.camera,
            n_landmarks=self.n_landmarks,
        )


@dataclass(frozen=True)
class Task:
    """One flight to run: its parameters, id and folder (relative to the campaign's)."""

    params: TaskParams
    keep_dataset: bool = False

    @property
    def id(self) -> str:
        return self.params.task_id

    @property
    def folder(self) -> str:
        p = self.params
        label = Path(p.dataset).name if p.dataset is not None else f"{p.scenario}-seed{p.seed}"
        return f"tasks/{label}-{self.id}"


# ----------------------------------------------------------------------------
# The spec
# ----------------------------------------------------------------------------


@dataclass(frozen=True)
class CampaignSpec:
    """Scenarios (and dataset folders) x seeds x the Cartesian product of ``grid``.

    ``grid`` maps every key of :data:`GRID_KEYS` to its tuple of values;
    :data:`SIMULATOR_KEYS` apply to simulated flights only.
    """

    name: str
    scenarios: tuple[str, ...]
    seeds: tuple[int, ...]
    grid: dict[str, tuple]
    datasets: tuple[str, ...] = ()
    baselines: bool = True
    keep_datasets: bool = False
    source: str = "<quick form>"

    def tasks(self) -> list[Task]:
        """Every task, scenarios first (grid, then seeds, in order), then datasets."""
        g = self.grid
        out = []
        for scenario in self.scenarios:
            for combo in itertools.product(*(g[k] for k in GRID_KEYS)):
                values = dict(zip(GRID_KEYS, combo, strict=True))
                for seed in self.seeds:
                    p = TaskParams(scenario, None, seed, **values, baselines=self.baselines)
                    out.append(Task(p, self.keep_datasets))
        for path in self.datasets:
            for eps, policy in itertools.product(g["eps"], g["fault_policy"]):
                fixed = dict.fromkeys(SIMULATOR_KEYS)
                p = TaskParams(
                    None,
                    path,
                    None,
                    **fixed,
                    eps=eps,
                    fault_policy=policy,
                    baselines=self.baselines,
                )
                out.append(Task(p, False))
        return out

    def to_dict(self) -> dict[str, Any]:
        """The resolved spec, as written to ``DIR/campaign.yaml``."""
        return to_builtin(
            {
                "name": self.name,
                "scenarios": list(self.scenarios),
                "datasets": list(self.datasets),
                "seeds": list(self.seeds),
                "grid": {k: list(v) for k, v in self.grid.items()},
                "baselines": self.baselines,
                "keep_datasets": self.keep_datasets,
            }
        )


def default_grid() -> dict[str, tuple]:
    """One value per grid key: the simulator's and estimator's defaults."""
    grid: dict[str, tuple] = dict.fromkeys(GRID_KEYS, (None,))
    grid["eps"] = (DEFAULT_EPS,)
    grid["fault_policy"] = ("restart",)
    return grid


def quick_spec(
    scenario: str,
    seeds: int,
    duration: float | None = None,
    first_seed: int = 0,
    baselines: bool = True,
) -> CampaignSpec:
    """The spec of ``ivpose campaign --scenario S --seeds N [--duration D]``."""
    doc: dict[str, Any] = {
        "name": scenario,
        "scenarios": [scenario],
        "seeds": {"first": first_seed, "count": seeds},
        "baselines": baselines,
    }
    if duration is not None:
        doc["grid"] = {"duration": duration}
    return parse_spec(doc, "<quick form>")


def load_spec(path: str | os.PathLike) -> CampaignSpec:
    """Read and validate a campaign spec file (YAML, ``yaml.safe_load``).

    Raises
    ------
    CampaignSpecError
        Naming the file, the line or key, the problem and its likely cause.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise CampaignSpecError(f"{path}: cannot be read ({exc})") from None
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" line {mark.line + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc)
        raise CampaignSpecError(
            f"{path}{where}: malformed YAML ({problem}; likely cause: an indentation or "
            "quoting mistake)"
        ) from None
    return parse_spec(doc, str(path), base=path.parent)


def parse_spec(doc: Any, source: str = "<spec>", base: Path | None = None) -> CampaignSpec:
    """Validate a spec mapping (see ``docs/campaign.md``); paths are relative to ``base``."""
    return _SpecParser(source, base or Path.cwd()).parse(doc)


@dataclass
class _SpecParser:
    source: str
    base: Path

    def error(self, key: str, problem: str, cause: str | None = None) -> CampaignSpecError:
        tail = f" (likely cause: {cause})" if cause else ""
        return CampaignSpecError(f"{self.source}: key '{key}': {problem}{tail}")

    def check_keys(self, mapping: dict, allowed: Sequence[str], prefix: str) -> None:
        for key in mapping:
            if key not in allowed:
                close = difflib.get_close_matches(str(key), allowed, n=1)
                cause = (
                    f"a typo for '{close[0]}'?" if close else f"known keys: {', '.join(allowed)}"
                )
                raise self.error(f"{prefix}{key}", "unknown key", cause)

    def parse(self, doc: Any) -> CampaignSpec:
        if not isinstance(doc, dict):
            raise CampaignSpecError(
                f"{self.source}: the top level must be a mapping of keys "
                f"({', '.join(TOP_KEYS)}), got {type(doc).__name__}"
            )
        self.check_keys(doc, TOP_KEYS, "")
        scenarios = tuple(self.names(doc.get("scenarios"), "scenarios", SCENARIOS))
        datasets = tuple(self.datasets(doc.get("datasets")))
        if not scenarios and not datasets:
            raise self.error("scenarios", "nothing to run", "give 'scenarios' and/or 'datasets'")
        seeds = self.seeds(doc.get("seeds")) if scenarios else ()
        if not scenarios and doc.get("seeds") is not None:
            raise self.error("seeds", "seeds apply to simulated scenarios only", "no 'scenarios'")
        grid = self.grid(doc.get("grid"), scenarios)
        name = doc.get("name", "campaign")
        if not isinstance(name, str) or not name.strip():
            raise self.error("name", f"expected a non-empty text, got {name!r}")
        return CampaignSpec(
            name=name.strip(),
            scenarios=scenarios,
            seeds=seeds,
            grid=grid,
            datasets=datasets,
            baselines=self.flag(doc, "baselines", True),
            keep_datasets=self.flag(doc, "keep_datasets", False),
            source=self.source,
        )

    def flag(self, doc: dict, key: str, default: bool) -> bool:
        value = doc.get(key, default)
        if not isinstance(value, bool):
            raise self.error(key, f"expected true or false, got {value!r}")
        return value

    def listed(self, raw: Any, key: str) -> list:
        values = raw if isinstance(raw, list) else [raw]
        if not values:
            raise self.error(key, "empty list: nothing to run")
        return values

    def unique(self, values: list, key: str) -> list:
        for i, v in enumerate(values):
            if v in values[:i]:
                raise self.error(key, f"value {v!r} is listed twice", "a copy-paste slip")
        return values

    def names(self, raw: Any, key: str, known: dict) -> list[str]:
        if raw is None:
            return []
        out = []
        for i, v in enumerate(self.listed(raw, key)):
            where = f"{key}[{i}]" if isinstance(raw, list) else key
            if not isinstance(v, str) or v not in known:
                close = difflib.get_close_matches(str(v), list(known), n=1)
                cause = f"a typo for '{close[0]}'?" if close else f"choose from {', '.join(known)}"
                raise self.error(where, f"unknown value {v!r}", cause)
            out.append(v)
        return self.unique(out, key)

    def datasets(self, raw: Any) -> list[str]:
        if raw is None:
            return []
        out = []
        for i, v in enumerate(self.listed(raw, "datasets")):
            where = f"datasets[{i}]" if isinstance(raw, list) else "datasets"
            if not isinstance(v, str):
                raise self.error(where, f"expected a folder path, got {v!r}")
            path = (self.base / v).resolve()
            if not (path / "dataset.yaml").is_file():
                raise self.error(
                    where,
                    f"{path} is not a dataset folder (no dataset.yaml)",
                    "paths are relative to the spec file's folder",
                )
            out.append(str(path))
        return self.unique(out, "datasets")

    def integer(self, v: Any, key: str, minimum: int) -> int:
        if isinstance(v, bool) or not isinstance(v, int) or v < minimum:
            raise self.error(key, f"expected an integer >= {minimum}, got {v!r}")
        return v

    def seeds(self, raw: Any) -> tuple[int, ...]:
        if raw is None:
            raise self.error(
                "seeds", "missing", "give a count (seeds: 200), {first, count} or a list"
            )
        if isinstance(raw, dict):
            self.check_keys(raw, ("first", "count"), "seeds.")
            first = self.integer(raw.get("first", 0), "seeds.first", 0)
            count = self.integer(raw.get("count"), "seeds.count", 1)
            return tuple(range(first, first + count))
        if isinstance(raw, list):
            values = [self.integer(v, f"seeds[{i}]", 0) for i, v in enumerate(raw)]
            return tuple(self.unique(self.listed(values, "seeds"), "seeds"))
        return tuple(range(self.integer(raw, "seeds", 1)))

    def number(self, v: Any, key: str) -> float:
        """A positive finite number (YAML strings such as ``1e-3`` accepted)."""
        try:
            x = float(v) if not isinstance(v, bool) else math.nan
        except (TypeError, ValueError):
            x = math.nan
        if not (math.isfinite(x) and x > 0.0):
            raise self.error(key, f"expected a positive number, got {v!r}")
        return x

    def grid(self, raw: Any, scenarios: tuple[str, ...]) -> dict[str, tuple]:
        grid = default_grid()
        if raw is None:
            return grid
        if not isinstance(raw, dict):
            raise self.error("grid", f"expected a mapping of grid keys, got {raw!r}")
        self.check_keys(raw, GRID_KEYS, "grid.")
        for key, value in raw.items():
            where = f"grid.{key}"
            if key in SIMULATOR_KEYS and not scenarios:
                raise self.error(where, "applies to simulated scenarios only", "no 'scenarios'")
            if key == "eps":
                triples = (
                    value
                    if isinstance(value, list) and value and all(isinstance(v, list) for v in value)
                    else [value]
                )
                values = [
                    self.eps(v, where if len(triples) == 1 else f"{where}[{i}]")
                    for i, v in enumerate(triples)
                ]
            else:
                items = self.listed(value, where)
                values = [
                    self.grid_value(key, v, f"{where}[{i}]" if isinstance(value, list) else where)
                    for i, v in enumerate(items)
                ]
            grid[key] = tuple(self.unique(values, where))
        for n in grid["n_landmarks"]:
            for s in scenarios:
                have = len(SCENARIOS[s].landmarks)
                if n is not None and n > have:
                    raise self.error(
                        "grid.n_landmarks", f"{n} exceeds the {have} landmarks of scenario '{s}'"
                    )
        return grid

    def eps(self, v: Any, key: str) -> tuple[float, float, float]:
        if not isinstance(v, list) or len(v) != 3:
            raise self.error(
                key,
                f"expected [x_m, y_m, yaw_deg], got {v!r}",
                "eps takes three numbers, e.g. [0.02, 0.02, 0.5]",
            )
        return tuple(self.number(x, key) for x in v)  # type: ignore[return-value]

    def grid_value(self, key: str, v: Any, where: str) -> Any:
        from ivpose.estimation.estimator import FaultPolicy

        policies = tuple(p.value for p in FaultPolicy)

        if key in SIMULATOR_KEYS and v is None:
            return None  # the simulator's default (duration: the whole flight)
        if key in ("duration", "pixel_bound", "altitude_bound"):
            return self.number(v, where)
        if key == "camera":
            return self.names(v, where, CAMERAS)[0]
        if key == "fault_policy":
            if v not in policies:
                raise self.error(where, f"unknown value {v!r}", f"choose from {policies}")
            return v
        return self.integer(v, where, 1)  # n_landmarks
