"""Scoring of localization results against ground truth.

Rules (see ``docs/dataset-format.md``):

* an ``ok`` epoch with a hull *contains* the truth when every position
  component lies in ``[lo, hi]`` and every angle ``a`` satisfies
  ``a + 2 k pi in [lo, hi]`` for some integer ``k`` (:func:`angle_contained`);
* the fault rate is the fraction of image epochs whose status is ``fault``;
* mean hull widths are over ``ok`` image epochs with a hull, per component,
  ignoring epochs where that component is unbounded (counted apart);
* errors are those of the point estimate at ``ok`` image epochs: horizontal
  ``hypot(dx, dy)`` in cm and ``|yaw error|`` wrapped to ``(-pi, pi]`` in
  degrees. Point-estimator epochs (no hull) are scored for errors only;
* protection levels (extension columns ``hpl``, ``vpl``, ``ypl``): their
  means over ``ok`` image epochs and the number of ``ok`` epochs whose true
  error exceeds a level (:func:`protection_summary`);
* a stated covariance (extension columns ``cov_x_x`` ... , the EKF): the
  fraction of ``ok`` image epochs whose ±3σ box and whose 99 % χ² ellipsoid
  (6 degrees of freedom) hold the truth, and the NEES (normalised
  estimation error squared) mean and fraction inside the two-sided 99 % χ²
  interval (:func:`covariance_integrity`). Angle errors are wrapped.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ivpose.io.dataset import json_ready
from ivpose.model.angles import AXES, angle_contained, pose_contained, wrap_angle
from ivpose.model.covariance import covariance_from_columns

if TYPE_CHECKING:  # pragma: no cover
    from rich.console import Console

    from ivpose.model.epoch import Epoch
    from ivpose.model.flight import Dataset


def contains(lo: np.ndarray, hi: np.ndarray, truth: np.ndarray) -> bool:
    """Hull ``[lo, hi]`` (6,) contains pose ``truth`` (6,) (angles modulo 2 pi)."""
    pos = bool(np.all((lo[:3] <= truth[:3]) & (truth[:3] <= hi[:3])))
    return pos and bool(np.all(angle_contained(lo[3:], hi[3:], truth[3:])))


def stats(values: list[float] | np.ndarray) -> dict[str, float]:
    """``mean``, ``median``, ``p95`` and ``max`` (NaN when empty)."""
    v = np.asarray(values, float)
    if v.size == 0:
        return dict.fromkeys(("mean", "median", "p95", "max"), math.nan)
    return {
        "mean": float(v.mean()),
        "median": float(np.median(v)),
        "p95": float(np.percentile(v, 95)),
        "max": float(v.max()),
    }


def _rate(hits: int, n: int) -> float | None:
    return hits / n if n else None


@dataclass
class Score:
    """Summary statistics of one run (SI units unless the name says otherwise)."""

    n_epochs: int
    n_image: int
    n_predict: int
    n_faults: int  # image epochs with status "fault"
    n_predict_faults: int
    fault_rate: float | None  # n_faults / n_image
    has_truth: bool
    containment_rate: float | None  # over ok epochs with a hull and a truth
    containment_rate_image: float | None
    containment_rate_predict: float | None
    n_not_contained: int
    mean_width: dict[str, float | None]  # metres / radians, ok image epochs
    n_unbounded: dict[str, int]
    err2d_cm: dict[str, float]
    yaw_deg: dict[str, float]
    n_scored: int  # ok image epochs with an estimate and a truth
    not_contained_t: list[float] = field(default_factory=list)
    n_checked: int = 0  # ok epochs with a hull and a truth (containment denominators)
    n_checked_image: int = 0
    protection: dict[str, Any] | None = None  # protection_summary (None: no hpl columns)
    covariance: dict[str, Any] | None = None  # covariance_integrity (None: no cov columns)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (NaN -> None); truth-based entries only with ground truth."""
        d = json_ready(asdict(self))
        if not self.has_truth:
            for key in (
                "containment_rate", "containment_rate_image", "containment_rate_predict",
                "n_not_contained", "err2d_cm", "yaw_deg", "n_scored", "not_contained_t",
                "n_checked", "n_checked_image",
            ):  # fmt: skip
                d.pop(key)
            if d["protection"] is not None:
                d["protection"] = {k: d["protection"][k] for k in PL_MEANS}
            d.pop("covariance")
        return d

    def print(self, console: Console | None = None) -> None:
        """Print the score as a rich table."""
        from rich.console import Console
        from rich.table import Table

        console = console or Console()
        table = Table(title="ivpose score", show_header=True)
        table.add_column("quantity")
        table.add_column("value", justify="right")
        for name, value in self._rows():
            table.add_row(name, value)
        console.print(table)

    def _rows(self) -> list[tuple[str, str]]:
        rows = [
            ("epochs (image / predict)", f"{self.n_epochs} ({self.n_image} / {self.n_predict})"),
            ("image faults", f"{self.n_faults} ({_pct(self.fault_rate)})"),
        ]
        for ax in AXES:
            w = self.mean_width[ax]
            scale, unit = (180.0 / np.pi, "deg") if ax in AXES[3:] else (100.0, "cm")
            txt = "-" if w is None else f"{w * scale:.2f} {unit}"
            if self.n_unbounded[ax]:
                txt += f" ({self.n_unbounded[ax]} unbounded)"
            rows.append((f"mean {ax} width", txt))
        if self.has_truth:
            rows += [
                ("containment (all)", _pct(self.containment_rate)),
                ("containment (image)", _pct(self.containment_rate_image)),
                ("containment (predict)", _pct(self.containment_rate_predict)),
                ("2D error cm mean/median/p95/max", _fmt_stats(self.err2d_cm)),
                ("yaw error deg mean/median/p95/max", _fmt_stats(self.yaw_deg)),
            ]
        if self.protection is not None:
            p = self.protection
            rows.append(
                (
                    "mean protection level h / v / yaw",
                    f"{_num(p['hpl_m'], 100.0)} cm / {_num(p['vpl_m'], 100.0)} cm / "
                    f"{_num(p['ypl_rad'], 180.0 / np.pi)} deg",
                )
            )
            if self.has_truth:
                rows.append(("epochs whose error exceeds a level", str(p["n_exceeded"])))
        if self.covariance is not None:
            c = self.covariance
            rows += [
                ("stated covariance: ±3σ box holds truth", _pct(c["box3sigma_rate"])),
                ("stated covariance: 99 % χ² ellipsoid holds truth", _pct(c["chi2_99_rate"])),
                ("NEES mean (6 dof: 6)", _num(c["nees_mean"])),
                ("NEES inside its 99 % χ² interval", _pct(c["nees_in_interval_rate"])),
            ]
        return rows


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100.0 * x:.2f} %"


def _num(x: float | None, scale: float = 1.0) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{x * scale:.2f}"


def _fmt_stats(s: dict[str, float]) -> str:
    return " / ".join("-" if math.isnan(s[k]) else f"{s[k]:.2f}" for k in s)


def _widths(epochs: list[Epoch]) -> tuple[dict[str, float | None], dict[str, int]]:
    """Mean widths per component over ok image epochs with a hull."""
    w = [e.hi - e.lo for e in epochs if e.kind == "image" and e.status == "ok" and e.lo is not None]
    arr = np.array(w, float).reshape(-1, 6)
    finite = np.isfinite(arr)
    mean = {}
    for j, ax in enumerate(AXES):
        col = arr[finite[:, j], j]
        mean[ax] = float(col.mean()) if col.size else None
    return mean, {ax: int((~finite[:, j]).sum()) for j, ax in enumerate(AXES)}


def score(dataset: Dataset, epochs: list[Epoch]) -> Score:
    """Score ``epochs`` (one run) against the dataset's ground truth.

    Parameters
    ----------
    dataset : Dataset
        The dataset the run used; without ground truth only counts and
        widths are computed.
    epochs : list of Epoch
        The run's output epochs.
    """
    image = [e for e in epochs if e.kind == "image"]
    n_faults = sum(e.status == "fault" for e in image)
    n_pred_faults = sum(e.status == "fault" for e in epochs if e.kind != "image")
    mean_width, unbounded = _widths(epochs)
    has_truth = dataset.groundtruth is not None
    hits = {"image": [0, 0], "predict": [0, 0]}
    missed: list[float] = []
    err2d: np.ndarray | list = []
    yaw: np.ndarray | list = []
    ok = [e for e in epochs if e.status == "ok"] if has_truth else []
    if ok:
        # one vectorized pass over all epochs (the truth interpolated at all times at once)
        t = np.array([e.t for e in ok], float)
        truth = dataset.truth_at_many(t)
        known = ~np.isnan(truth[:, 0])
        is_image = np.array([e.kind == "image" for e in ok])
        hulled = np.array([e.lo is not None and e.hi is not None for e in ok])
        nan6 = np.full(6, np.nan)
        lo = np.array([nan6 if e.lo is None else np.asarray(e.lo, float) for e in ok])
        hi = np.array([nan6 if e.hi is None else np.asarray(e.hi, float) for e in ok])
        scored = known & hulled
        inside = np.zeros(len(ok), dtype=bool)
        inside[scored] = pose_contained(lo[scored], hi[scored], truth[scored])
        for kind, mask in (("image", is_image), ("predict", ~is_image)):
            hits[kind] = [int((inside & scored & mask).sum()), int((scored & mask).sum())]
        missed = [float(x) for x in t[scored & ~inside]]
        with_est = known & is_image & np.array([e.estimate is not None for e in ok])
        est = np.array(
            [np.asarray(e.estimate, float) for e, w in zip(ok, with_est, strict=True) if w]
        )
        est = est.reshape(-1, 6)
        d = est - truth[with_est]
        err2d = 100.0 * np.hypot(d[:, 0], d[:, 1])
        yaw = np.degrees(np.abs(wrap_angle(d[:, 5])))
    n_hit = hits["image"][0] + hits["predict"][0]
    n_all = hits["image"][1] + hits["predict"][1]
    truth_of = _truth_lookup(dataset, epochs) if has_truth else None
    return Score(
        n_epochs=len(epochs),
        n_image=len(image),
        n_predict=len(epochs) - len(image),
        n_faults=n_faults,
        n_predict_faults=n_pred_faults,
        fault_rate=_rate(n_faults, len(image)),
        has_truth=has_truth,
        containment_rate=_rate(n_hit, n_all),
        containment_rate_image=_rate(*hits["image"]),
        containment_rate_predict=_rate(*hits["predict"]),
        n_not_contained=n_all - n_hit,
        mean_width=mean_width,
        n_unbounded=unbounded,
        err2d_cm=stats(err2d),
        yaw_deg=stats(yaw),
        n_scored=len(err2d),
        not_contained_t=missed,
        n_checked=n_all,
        n_checked_image=hits["image"][1],
        protection=protection_summary(epochs, truth_of),
        covariance=covariance_integrity(epochs, truth_of) if has_truth else None,
    )


def _truth_lookup(dataset: Dataset, epochs: Sequence[Epoch]):
    """``dataset.truth_at`` with the epochs' times interpolated in one vectorized call.

    :meth:`~ivpose.model.flight.Dataset.truth_at_many` interpolates each time
    independently, so the rows are those ``truth_at`` gives; other times
    fall back to ``truth_at``.
    """
    t = [float(e.t) for e in epochs]
    rows = dataset.truth_at_many(np.array(t, float))
    table = {ti: (None if np.isnan(row[0]) else row) for ti, row in zip(t, rows, strict=True)}

    def truth_at(ti: float) -> np.ndarray | None:
        key = float(ti)
        return table[key] if key in table else dataset.truth_at(key)

    return truth_at


#: Keys of :func:`protection_summary` that need no ground truth.
PL_MEANS = ("hpl_m", "vpl_m", "ypl_rad", "n_epochs")


def true_errors(estimate: np.ndarray, truth: np.ndarray) -> tuple[float, float, float]:
    """Horizontal (m), vertical (m) and yaw (rad, wrapped) errors of an estimate."""
    d = np.asarray(estimate, float) - np.asarray(truth, float)
    return float(np.hypot(d[0], d[1])), abs(float(d[2])), abs(float(wrap_angle(d[5])))


def protection_summary(epochs: Sequence[Epoch], truth_at=None) -> dict[str, Any] | None:
    """Mean protection levels of the ``ok`` image epochs, and their violations.

    Returns ``None`` when no epoch has the ``hpl``/``vpl``/``ypl`` columns.
    With ``truth_at`` (the scorer's ground truth): ``n_exceeded``, the ``ok``
    epochs (image and predict) whose true error exceeds one of its levels,
    and the mean true errors of the image epochs with levels, for comparison.
    """
    with_pl = [e for e in epochs if e.ok and all(k in e.extra for k in ("hpl", "vpl", "ypl"))]
    if not with_pl:
        return None
    image = [e for e in with_pl if e.kind == "image"]
    levels = np.array([[e.extra[k] for k in ("hpl", "vpl", "ypl")] for e in image], float)
    levels = levels.reshape(-1, 3)

    def mean(j: int) -> float | None:
        col = levels[np.isfinite(levels[:, j]), j]
        return float(col.mean()) if col.size else None

    out: dict[str, Any] = {
        "hpl_m": mean(0), "vpl_m": mean(1), "ypl_rad": mean(2), "n_epochs": len(image),
    }  # fmt: skip
    if truth_at is None:
        return out
    exceeded, errs = 0, []
    for e in with_pl:
        truth = truth_at(e.t)
        if truth is None or e.estimate is None:
            continue
        err = true_errors(e.estimate, truth)
        levels = [float(e.extra[k]) for k in ("hpl", "vpl", "ypl")]
        exceeded += int(any(err[j] > levels[j] for j in range(3)))
        if e.kind == "image":
            errs.append(err)
    arr = np.array(errs, float).reshape(-1, 3)
    out["n_exceeded"] = exceeded
    out["mean_true_error"] = {
        k: float(arr[:, j].mean()) if arr.size else None
        for j, k in enumerate(("horizontal_m", "vertical_m", "yaw_rad"))
    }
    return out


#: χ² quantiles with 6 degrees of freedom (``scipy.stats.chi2.ppf``, checked by a test):
#: 99 % (the ellipsoid) and the two-sided 99 % interval (0.5 % and 99.5 %).
CHI2_6DOF_99 = 16.811893829770927
CHI2_6DOF_INTERVAL_99 = (0.6757267774554667, 18.547584178511087)


def covariance_integrity(epochs: Sequence[Epoch], truth_at) -> dict[str, Any] | None:
    """Integrity of a stated covariance (``cov_*`` columns) at ``ok`` image epochs.

    Returns ``None`` when no epoch carries a covariance. ``box3sigma_rate``:
    every coordinate error within 3 standard deviations; ``chi2_99_rate``:
    ``NEES <= CHI2_6DOF_99``; ``nees_mean``; ``nees_in_interval_rate``: NEES
    inside :data:`CHI2_6DOF_INTERVAL_99`.
    """
    box, ell, inside, nees = 0, 0, 0, []
    for e in epochs:
        if not (e.ok and e.kind == "image" and e.estimate is not None):
            continue
        P = covariance_from_columns(e.extra)
        truth = truth_at(e.t)
        if P is None or truth is None:
            continue
        d = np.asarray(e.estimate, float) - truth
        d[3:] = wrap_angle(d[3:])
        sd = np.sqrt(np.clip(np.diag(P), 0.0, None))
        box += int(np.all(np.abs(d) <= 3.0 * sd))
        try:
            q = float(d @ np.linalg.solve(P, d))
        except np.linalg.LinAlgError:
            q = math.inf
        nees.append(q)
        ell += int(q <= CHI2_6DOF_99)
        inside += int(CHI2_6DOF_INTERVAL_99[0] <= q <= CHI2_6DOF_INTERVAL_99[1])
    n = len(nees)
    if n == 0:
        return None
    return {
        "n_epochs": n,
        "box3sigma_rate": box / n,
        "chi2_99_rate": ell / n,
        "nees_mean": float(np.mean(nees)),
        "nees_in_interval_rate": inside / n,
    }


def pose_error(ds: Dataset, epochs: Sequence[Epoch]) -> dict[str, np.ndarray]:
    """Image-epoch bounds and midpoint relative to ground truth (Fig. 8).

    Returns
    -------
    dict
        ``t`` and, for ``x``, ``y`` (cm) and ``yaw`` (deg), arrays ``lo``,
        ``hi``, ``mid`` of ``value - truth`` (NaN at faults and where a bound
        is infinite). Yaw differences are wrapped at the midpoint.
    """
    ts, rows = [], []
    for e in epochs:
        if e.kind != "image":
            continue
        truth = ds.truth_at(e.t)
        row = np.full((3, 3), np.nan)  # (lo, mid, hi) x (x, y, yaw)
        if e.status == "ok" and e.lo is not None and truth is not None:
            lo, hi = np.asarray(e.lo, float), np.asarray(e.hi, float)
            with np.errstate(invalid="ignore"):
                mid = 0.5 * (lo + hi)
            for j, (ax, k) in enumerate(((0, 100.0), (1, 100.0))):
                row[:, j] = k * (np.array([lo[ax], mid[ax], hi[ax]]) - truth[ax])
            if np.isfinite(mid[5]):
                d = float(wrap_angle(mid[5] - truth[5]))
                row[:, 2] = np.degrees([d - (mid[5] - lo[5]), d, d + (hi[5] - mid[5])])
        ts.append(e.t)
        rows.append(row)
    arr = np.array(rows).reshape(-1, 3, 3)
    arr[~np.isfinite(arr)] = np.nan
    out: dict[str, np.ndarray] = {"t": np.array(ts)}
    for j, ax in enumerate(("x", "y", "yaw")):
        out[ax] = {"lo": arr[:, 0, j], "mid": arr[:, 1, j], "hi": arr[:, 2, j]}
    return out


def horizontal_error(ds: Dataset, epochs: Sequence[Epoch]) -> tuple[np.ndarray, np.ndarray]:
    """Times and 2-D errors (cm) of the point estimates at image epochs (NaN: none)."""
    ts, errs = [], []
    for e in epochs:
        if e.kind != "image":
            continue
        truth = ds.truth_at(e.t)
        err = math.nan
        if e.status == "ok" and e.estimate is not None and truth is not None:
            est = np.asarray(e.estimate, float)
            err = 100.0 * float(np.hypot(*(est[:2] - truth[:2])))
        ts.append(e.t)
        errs.append(err)
    return np.array(ts), np.array(errs)


#: Fault rate of the image epochs above which :func:`run_warnings` warns.
FAULT_WARNING_RATE = 0.5


def run_warnings(n_image: int, n_faults: int) -> list[str]:
    """Warnings about a run's outcome (``summary.json`` key ``warnings``).

    More than :data:`FAULT_WARNING_RATE` of the image epochs being faults
    almost always means wrong data rather than faulty measurements.
    """
    if n_image and n_faults > FAULT_WARNING_RATE * n_image:
        return [
            f"{n_faults} of {n_image} image epochs ({100.0 * n_faults / n_image:.0f} %) are "
            "faults, more than half: the data likely break their own bounds. Likely causes: "
            "times or angles in the wrong unit (nanoseconds, degrees), bounds too tight for the "
            "sensors (bounds.pixel, bounds.altitude, bounds.attitude), a wrong camera mounting "
            "(camera.T_robot_camera) or intrinsics, or detections of the wrong landmarks"
        ]
    return []


def summarize(
    dataset: Dataset,
    epochs: Sequence[Epoch],
    meta: dict | None = None,
    scores: Score | None = None,
) -> dict:
    """The ``summary.json`` content: dataset, counts, rates, widths, scores, warnings, meta.

    ``scores`` is :func:`score` of the same epochs when the caller has it already.
    """
    scores = (scores or score(dataset, list(epochs))).to_dict()
    return {
        "dataset": dataset.name,
        "n_frames": int(dataset.n_frames),
        **scores,
        "warnings": run_warnings(scores["n_image"], scores["n_faults"]),
        "meta": json_ready(meta or {}),
    }


#: Extra columns of a point estimator's epochs holding its standard deviations
#: (the EKF baseline writes them, :func:`ivpose.baselines.ekf.run_ekf`).
SD_COLUMNS = tuple(f"sd_{ax}" for ax in AXES)


def sigma_containment(dataset: Dataset, epochs: list[Epoch], k: float = 3.0) -> tuple[int, int]:
    """How often the truth lies within ``k`` standard deviations of a point estimate.

    An ok image epoch with an estimate, every one of :data:`SD_COLUMNS` in
    its ``extra`` and a truth is *checked*; it is *inside* when
    ``|estimate - truth| <= k sd`` on all six axes (angle differences
    wrapped to ``[-pi, pi)``): the per-axis ``k``-sigma box, the integrity
    claim a Gaussian filter makes.

    Returns
    -------
    inside, checked : int
    """
    inside = checked = 0
    for e in epochs:
        if e.kind != "image" or e.status != "ok" or e.estimate is None:
            continue
        if not all(c in e.extra for c in SD_COLUMNS):
            continue
        truth = dataset.truth_at(e.t)
        if truth is None:
            continue
        d = np.asarray(e.estimate, float) - truth
        d[3:] = wrap_angle(d[3:])
        sd = np.array([float(e.extra[c]) for c in SD_COLUMNS])
        checked += 1
        inside += bool(np.all(np.abs(d) <= k * sd))
    return inside, checked
