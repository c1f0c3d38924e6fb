"""A simulator calibrated from data: identified friction and inertias, grey-box fitted hysteresis mechanism.

Report §6.2, recommendation 4: put the identified, decoupled input and output friction models
into the simulation model and run the CPA experiment again. :func:`calibrate_rig` builds that
simulation model as a rig file, in two stages.

1. **From the fits** (``dhcvt fit friction``), each value written with its source:

   * input and output friction, Coulomb F_c and viscous F_v (coast-downs, report §4.8);
   * inertias from the drill's spin-ups: flywheel side J_in, and the load side J_load − J_hs1
     (the spin-up estimate is of everything turning at load speed, load disc + fixed hemisphere;
     J_hs1 is kept from the base);
   * reconfiguration friction: the friction-sweep measures the whole friction seen at the motor
     shaft, motor + contact reflected through the reduction N (≈ 201.6), so the contact
     (LuGre) levels follow as F_c,contact = (F_c,sweep − F_c,motor)·N / (1 + a·sin φ₀) and
     σ2 = (F_v,sweep − F_v,motor)·N², with the motor's own friction kept from the base (the
     sweep cannot tell the two apart). The Coulomb level is only the *start* of stage 2.

2. **Grey-box calibration** of the mechanism parameters that shape the motor-angle → sphere-angle
   hysteresis (DESIGN §3: the loop half-width grows with the gearbox backlash and with
   F_c/k of the contact friction against the flex-arm compliance). By default three:

   * ``reconfiguration.gearbox_backlash_rad`` (the flat part of a reversal),
   * ``reconfiguration.lugre_coulomb_torque_Nm`` (the contact friction level; the static level
     ``lugre_static_torque_Nm`` moves with it, keeping the base's F_s/F_c),
   * ``reconfiguration.flex_arm_stiffness_Nm_per_rad`` (the slope after a reversal).

   Every given ``sweep``/``minor-loops``/``ratio-test`` dataset is run again on the candidate
   rig with the plan and options it records (``meta.json``), through the ordinary rig backend and
   run loop, and both records go through the same encoder-only processing
   (:func:`dhcvt.ident.hysteresis_fit.hysteresis_record`: motor encoder angle, sphere angle from
   Δθ_load/Δθ_flywheel and the inverse of eq. 5.1). The residuals are the differences of the
   sphere angles at the measured samples' times (both runs follow the same schedule), solved
   with :func:`scipy.optimize.least_squares` over p = p_start·exp(x) (positive, scale-free
   parameters; finite-difference Jacobian).

The measured loops are the datasets' encoder data: ``truth_`` columns are dropped on reading.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dhcvt.acquisition.errors import InvalidParameterError
from dhcvt.acquisition.rig_params import RigParams, load_rig_params
from dhcvt.datasets.storage import make_directory
from dhcvt.ident.errors import IdentificationError
from dhcvt.validation.rig_file import replace_rig_values, rig_value, write_rig_toml

__all__ = [
    "CALIBRATED_KEYS_DEFAULT",
    "CalibrationResult",
    "LINKED_KEYS",
    "calibrate_rig",
    "loop_residuals_rad",
    "rig_from_fits",
]

#: The mechanism parameters fitted by default (module docstring).
CALIBRATED_KEYS_DEFAULT = (
    "reconfiguration.gearbox_backlash_rad",
    "reconfiguration.lugre_coulomb_torque_Nm",
    "reconfiguration.flex_arm_stiffness_Nm_per_rad",
)

#: Keys scaled by the same factor as the calibrated key they follow.
LINKED_KEYS: dict[str, tuple[str, ...]] = {
    "reconfiguration.lugre_coulomb_torque_Nm": ("reconfiguration.lugre_static_torque_Nm",),
}

#: Experiments whose records the grey-box fit replays (continuous motor-angle → sphere-angle records).
LOOP_EXPERIMENTS = ("sweep", "minor-loops", "ratio-test")


@dataclass(frozen=True)
class CalibrationResult:
    """The calibrated rig and how every value was obtained.

    Attributes
    ----------
    params : RigParams
        The calibrated rig.
    provenance : dict
        Dotted key → ``{"source": "fit" | "calibration" | "base", "detail": str}`` for every
        numeric key of the rig file.
    residuals : dict
        Per dataset: RMS sphere-angle residual (rad) at the start and at the end of the grey-box
        fit, and the number of compared samples.
    calibrated : dict
        Calibrated key → start value, final value and an approximate standard deviation
        (from the Jacobian at the solution, scaled by the residual variance).
    optimizer : dict
        ``nfev``, ``status``, ``message``, ``cost`` and wall time of the least-squares fit.
    """

    params: RigParams
    provenance: Mapping[str, Mapping[str, str]]
    residuals: Mapping[str, Mapping[str, float]]
    calibrated: Mapping[str, Mapping[str, float]]
    optimizer: Mapping[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": "dhcvt-calibration",
            "format_version": 1,
            "rig": self.params.to_dict(),
            "provenance": {k: dict(v) for k, v in self.provenance.items()},
            "residuals": {k: dict(v) for k, v in self.residuals.items()},
            "calibrated": {k: dict(v) for k, v in self.calibrated.items()},
            "optimizer": dict(self.optimizer),
        }


# --- stage 1: values from the fits ----------------------------------------------------------

def _read_json(path: str | os.PathLike[str], what: str) -> dict[str, Any]:
    try:
        doc = json.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as exc:
        raise InvalidParameterError(f"{what}: cannot read {os.fspath(path)} ({exc.strerror})") from None
    except json.JSONDecodeError as exc:
        raise InvalidParameterError(f"{what}: {os.fspath(path)} is not JSON ({exc})") from None
    if not isinstance(doc, dict):
        raise InvalidParameterError(f"{what}: {os.fspath(path)}: expected a JSON object")
    return doc


def _number(doc: Mapping[str, Any], key: str, where: str) -> float:
    v = doc.get(key)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise InvalidParameterError(f"{where}: key {key!r} must be a finite number, got {v!r}")
    return float(v)


def rig_from_fits(base: RigParams, friction_doc: Mapping[str, Any], *,
                  source: str = "friction.json") -> tuple[RigParams, dict[str, dict[str, str]]]:
    """Stage 1 (module docstring): the base with the identified friction and inertias.

    Parameters
    ----------
    base : RigParams
        Start values of everything not identified.
    friction_doc : mapping
        A ``dhcvt-friction`` document (``dhcvt fit friction``).
    source : str
        Name of the document in the provenance.

    Returns
    -------
    (RigParams, dict)
        The rig and the provenance of the values set here.
    """
    if friction_doc.get("format") not in (None, "dhcvt-friction"):
        raise InvalidParameterError(f"{source}: format {friction_doc.get('format')!r}; expected 'dhcvt-friction'")
    values: dict[str, float] = {}
    prov: dict[str, dict[str, str]] = {}

    def put(key: str, value: float, detail: str) -> None:
        values[key] = value
        prov[key] = {"source": "fit", "detail": f"{source}: {detail}"}

    for side, table in (("input", "input_friction"), ("output", "output_friction")):
        est = friction_doc.get(side)
        if not est:
            continue
        where = f"{source}: '{side}'"
        put(f"{table}.coulomb_torque_Nm", _number(est, "coulomb_torque_Nm", where), f"{side} Coulomb ({est.get('method', 'fit')})")
        put(f"{table}.viscous_Nm_s_per_rad", _number(est, "viscous_Nm_s_per_rad", where), f"{side} viscous")
    inertia = friction_doc.get("inertia")
    if inertia:
        where = f"{source}: 'inertia'"
        put("drive_train.flywheel_inertia_kg_m2", _number(inertia, "input_inertia_kg_m2", where), "spin-up inertia, input side")
        j_load = _number(inertia, "load_inertia_kg_m2", where) - base.drive_train.fixed_hemisphere_inertia_kg_m2
        if j_load > 0:
            put("drive_train.load_inertia_kg_m2", j_load,
                "spin-up inertia at load speed minus the base's fixed-hemisphere inertia")
    rec = friction_doc.get("reconfiguration")
    if rec:
        where = f"{source}: 'reconfiguration'"
        m = base.reconfiguration
        N = m.reduction()
        scale = 1.0 + m.contact_force_angle_gain * math.sin(base.motor_to_sphere.sphere_angle_at_motor_zero_rad)
        f_c = (_number(rec, "coulomb_torque_Nm", where) - m.motor_coulomb_torque_Nm) * N / scale
        f_v = (_number(rec, "viscous_Nm_s_per_rad", where) - m.motor_viscous_Nm_s_per_rad) * N**2
        if f_c > 0:
            ratio_s_c = m.lugre_static_torque_Nm / m.lugre_coulomb_torque_Nm
            put("reconfiguration.lugre_coulomb_torque_Nm", f_c,
                "friction-sweep Coulomb at the motor minus the base's motor Coulomb, times N, over (1 + a·sin φ0)")
            put("reconfiguration.lugre_static_torque_Nm", f_c * ratio_s_c, "the Coulomb level times the base's F_s/F_c")
        if f_v > 0:
            put("reconfiguration.lugre_viscous_Nm_s_per_rad", f_v,
                "friction-sweep viscous at the motor minus the base's motor viscous, times N²")
    return replace_rig_values(base, values), prov


# --- stage 2: grey-box fit of the loops ---------------------------------------------------

def _loop_record(path: str | os.PathLike[str], decimate_s: float) -> Any:
    from dhcvt.datasets.dataset import read_dataset
    from dhcvt.ident.hysteresis_fit import hysteresis_record

    return hysteresis_record(read_dataset(path, allow_incomplete=True).without_truth(), decimate_s=decimate_s)


def loop_residuals_rad(measured: Any, simulated: Any, *, block_s: float = 0.5) -> np.ndarray:
    """Sphere-angle residuals, simulated − measured, averaged over blocks of ``block_s`` (rad).

    Both are :class:`~dhcvt.ident.hysteresis_fit.HysteresisRecord` of runs of the same plan, so
    equal times mean equal commanded motor angles: the simulated angle is interpolated at the
    measured samples' times. The block means (consecutive stretches of ``block_s`` of the
    measured record) keep the loop's shape and drop the sample-to-sample jitter of the encoder
    quantisation, which would otherwise dominate a finite-difference Jacobian. Shape
    (n_blocks,); an empty simulated record gives π/2 everywhere (the worst case).
    """
    t = np.asarray(measured.t_s)
    block = np.floor((t - t[0]) / block_s).astype(int) if t.size else np.zeros(0, dtype=int)
    n_blocks = int(block[-1]) + 1 if t.size else 0
    counts = np.bincount(block, minlength=n_blocks)
    keep = counts > 0
    t_sim = np.asarray(simulated.t_s) if simulated is not None else np.zeros(0)
    if t_sim.size == 0:
        return np.full(int(keep.sum()), math.pi / 2)
    r = np.interp(t, t_sim, simulated.sphere_angle_rad) - np.asarray(measured.sphere_angle_rad)
    sums = np.bincount(block, weights=r, minlength=n_blocks)
    return sums[keep] / counts[keep]


@dataclass
class _Replay:
    """Runs the plans of the measured datasets on candidate rigs (one evaluation = all datasets)."""

    datasets: Sequence[str]
    measured: Sequence[Any]
    work_dir: Path
    seed: int | None
    decimate_s: float = 0.01
    block_s: float = 0.5
    n_eval: int = 0
    cache: dict[tuple[float, ...], np.ndarray] = field(default_factory=dict)

    def run(self, params: RigParams, key: tuple[float, ...] | None = None) -> list[np.ndarray]:
        from dhcvt.acquisition.backends import make_rig
        from dhcvt.acquisition.plans import make_plan
        from dhcvt.acquisition.run_loop import run_plan
        from dhcvt.datasets.dataset import read_dataset

        self.n_eval += 1
        out = []
        for i, path in enumerate(self.datasets):
            ds = read_dataset(path, allow_incomplete=True)
            exp = ds.meta["experiment"]
            run_dir = self.work_dir / f"eval-{self.n_eval:04d}-{i}"
            rig_path = write_rig_toml(self.work_dir / f"eval-{self.n_eval:04d}.toml", params)
            seed = self.seed if self.seed is not None else int(ds.meta.get("seed") or 0)
            rig = make_rig("sim", rig=rig_path, seed=seed)
            try:
                run_plan(rig, make_plan(exp["name"], **exp.get("parameters", {})), run_dir,
                         progress=False, truth_channels=())
            finally:
                rig.close()
            try:
                sim = _loop_record(run_dir, self.decimate_s)
            except IdentificationError:  # a candidate whose run shows no loop gets the worst residual
                sim = None
            out.append(loop_residuals_rad(self.measured[i], sim, block_s=self.block_s))
            shutil.rmtree(run_dir, ignore_errors=True)
            os.unlink(rig_path)
        return out


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if x.size else float("nan")


def _require_replay_space(work_dir: str | os.PathLike[str] | None, rig: RigParams,
                          paths: Sequence[str | os.PathLike[str]]) -> None:
    """Refuse a calibration whose largest replay (truth-free, one at a time) may not fit."""
    from dhcvt.acquisition.plans import make_plan
    from dhcvt.acquisition.run_loop import planned_dataset_bytes
    from dhcvt.datasets.dataset import read_meta
    from dhcvt.datasets.space import require_free_space

    bits = max(int(spec.counter_bits) for spec in rig.encoders.values())
    need = 0
    for path in paths:
        exp = read_meta(path)["experiment"]
        plan = make_plan(exp["name"], **exp.get("parameters", {}))
        need = max(need, planned_dataset_bytes(plan, float(rig.control_period_s), (), counter_bits=bits))
    where = work_dir if work_dir is not None else tempfile.gettempdir()
    require_free_space(where, need, what="the largest replayed dataset (scratch directory)")


def calibrate_rig(
    base: RigParams | str | os.PathLike[str],
    friction: str | os.PathLike[str] | Mapping[str, Any],
    datasets: Sequence[str | os.PathLike[str]] = (),
    *,
    compensator: str | os.PathLike[str] | None = None,
    keys: Sequence[str] = CALIBRATED_KEYS_DEFAULT,
    seed: int | None = None,
    max_nfev: int = 15,
    decimate_s: float = 0.01,
    block_s: float = 0.5,
    diff_step: float = 0.1,
    bound_factor: float = 4.0,
    work_dir: str | os.PathLike[str] | None = None,
    log: Callable[[str], None] | None = None,
    check_space: bool = True,
) -> CalibrationResult:
    """Calibrate a rig file from identification results and loop datasets (module docstring).

    Parameters
    ----------
    base : RigParams or path
        Start values (a rig file; ``as-built``/``as-simulated`` by name).
    friction : path or mapping
        ``dhcvt fit friction`` document.
    datasets : sequence of path-like
        ``sweep``/``minor-loops``/``ratio-test`` datasets whose loops the simulator must reproduce.
        Empty: the sources recorded in ``compensator``'s provenance.
    compensator : path-like, optional
        ``dhcvt fit hysteresis`` document: its source datasets are the default ``datasets``, and its
        held-out RMS is reported beside the residuals (what the PI model itself achieves).
    keys : sequence of str
        Dotted rig keys fitted in stage 2 (:data:`CALIBRATED_KEYS_DEFAULT`; empty: stage 1 only).
    seed : int, optional
        Simulator noise seed of the replays (default: each dataset's recorded seed).
    max_nfev : int
        Largest number of residual evaluations of the least-squares solver; each replays every
        dataset once, and each Jacobian costs one more replay per calibrated key.
    decimate_s : float
        Spacing of the compared samples, s.
    block_s : float
        Residuals are averaged over blocks of this length, s (:func:`loop_residuals_rad`).
    diff_step : float
        Finite-difference step of the Jacobian, relative (0.1: 10 % of each parameter).
    bound_factor : float
        Each calibrated parameter stays within [start/f, start·f].
    work_dir : path-like, optional
        Scratch directory of the replays (default a temporary one, removed afterwards).
    log : callable, optional
        Receives a line per evaluation.
    check_space : bool
        Before the first replay, refuse (:class:`~dhcvt.datasets.errors.InsufficientSpaceError`)
        when the scratch directory cannot hold the largest replayed dataset (one at a time, each
        removed after its residuals); ``False`` skips the check.

    Returns
    -------
    CalibrationResult
    """
    from scipy.optimize import least_squares

    base_params = base if isinstance(base, RigParams) else load_rig_params(base)
    base_name = base_params.name if isinstance(base, RigParams) else os.fspath(base)
    if isinstance(friction, Mapping):
        fr_doc, fr_name = dict(friction), "friction document"
    else:
        fr_doc, fr_name = _read_json(friction, "friction"), os.fspath(friction)
    start, prov = rig_from_fits(base_params, fr_doc, source=fr_name)

    comp_doc = _read_json(compensator, "compensator") if compensator is not None else None
    paths = [os.fspath(p) for p in datasets]
    if not paths and comp_doc is not None:
        paths = [s["path"] for s in comp_doc.get("provenance", {}).get("sources", []) if s.get("experiment") in LOOP_EXPERIMENTS]
    keys = tuple(keys)
    for k in keys:
        rig_value(start, k)  # names an unknown key
        if rig_value(start, k) <= 0:
            raise InvalidParameterError(f"calibrated key {k!r}: start value must be > 0, got {rig_value(start, k)!r}")
    if keys and not paths:
        raise InvalidParameterError(
            "datasets: no sweep/minor-loops dataset given (and no compensator whose sources name them); "
            "the grey-box fit needs measured loops"
        )
    from dhcvt.datasets.dataset import read_dataset
    from dhcvt.ident.hysteresis_fit import hysteresis_record

    measured = []
    for p in paths:
        ds = read_dataset(p, allow_incomplete=True).without_truth()
        if ds.experiment not in LOOP_EXPERIMENTS:
            raise InvalidParameterError(
                f"{p}: experiment {ds.experiment!r}; the calibration replays {list(LOOP_EXPERIMENTS)} datasets"
            )
        measured.append(hysteresis_record(ds, decimate_s=decimate_s))

    start_values = {k: rig_value(start, k) for k in keys}
    linked = {k: {lk: rig_value(start, lk) for lk in LINKED_KEYS.get(k, ())} for k in keys}

    def params_at(x: np.ndarray) -> RigParams:
        vals: dict[str, float] = {}
        for xi, k in zip(x, keys, strict=True):
            f = math.exp(float(xi))
            vals[k] = start_values[k] * f
            for lk, v0 in linked[k].items():
                vals[lk] = v0 * f
        return replace_rig_values(start, vals)

    if check_space and paths:
        _require_replay_space(work_dir, start, paths)
    tmp_owner = None
    if work_dir is None:
        tmp_owner = tempfile.mkdtemp(prefix="dhcvt-calibrate-")
        wd = Path(tmp_owner)
    else:
        wd = Path(work_dir)
        make_directory(wd, what="the calibration's scratch directory")
    replay = _Replay(paths, measured, wd, seed, decimate_s, block_s)
    labels = [Path(p).name for p in paths]
    if len(set(labels)) != len(labels):
        labels = [f"{i}:{n}" for i, n in enumerate(labels)]

    def fun(x: np.ndarray) -> np.ndarray:
        key = tuple(np.round(x, 12))
        if key not in replay.cache:
            t0 = time.perf_counter()
            parts = replay.run(params_at(x))
            replay.cache[key] = np.concatenate(parts)
            if log is not None:
                text = ", ".join(f"{k.split('.')[-1]}={start_values[k] * math.exp(xi):.4g}" for k, xi in zip(keys, x, strict=True))
                log(f"  eval {replay.n_eval}: {text}: RMS {math.degrees(_rms(replay.cache[key])):.4f}° "
                    f"({time.perf_counter() - t0:.1f} s)")
        return replay.cache[key]

    def jac(x: np.ndarray) -> np.ndarray:
        # Forward differences in log-parameter space: a step of ``diff_step`` is the same
        # relative change of every parameter (scipy's relative step degenerates at x = 0).
        f0 = fun(x)
        cols = []
        for j in range(len(x)):
            xj = np.array(x, dtype=float)
            h = diff_step if xj[j] + diff_step <= lim else -diff_step
            xj[j] += h
            cols.append((fun(xj) - f0) / h)
        return np.column_stack(cols)

    lim = math.log(bound_factor)
    t_start = time.perf_counter()
    try:
        residuals: dict[str, dict[str, Any]] = {}
        calibrated: dict[str, dict[str, float]] = {}
        optimizer: dict[str, Any] = {}
        if keys:
            x0 = np.zeros(len(keys))
            parts0 = replay.run(params_at(x0))
            replay.cache[tuple(np.round(x0, 12))] = np.concatenate(parts0)
            sol = least_squares(fun, x0, jac=jac, bounds=(-lim, lim), method="trf", x_scale=1.0, xtol=1e-2, ftol=1e-4, gtol=1e-8, max_nfev=max_nfev)
            x = sol.x
            parts1 = replay.run(params_at(x)) if tuple(np.round(x, 12)) not in replay.cache else None
            final = np.concatenate(parts1) if parts1 is not None else replay.cache[tuple(np.round(x, 12))]
            offsets = np.cumsum([0] + [p.size for p in parts0])
            for i, lab in enumerate(labels):
                r0 = parts0[i]
                r1 = final[offsets[i]:offsets[i + 1]]
                residuals[lab] = {"path": paths[i], "n_blocks": int(r1.size), "block_s": block_s, "rms_start_rad": _rms(r0),
                                  "rms_final_rad": _rms(r1), "max_abs_final_rad": float(np.max(np.abs(r1)))}
            dof = max(1, final.size - len(keys))
            s2 = float(np.sum(final**2)) / dof
            try:
                cov_x = np.linalg.inv(sol.jac.T @ sol.jac) * s2
                std_x = np.sqrt(np.clip(np.diag(cov_x), 0, None))
            except np.linalg.LinAlgError:
                std_x = np.full(len(keys), float("nan"))
            for k, xi, sx in zip(keys, x, std_x, strict=True):
                v = start_values[k] * math.exp(float(xi))
                calibrated[k] = {"start": start_values[k], "final": v, "std": v * float(sx)}
            optimizer = {"method": f"scipy.optimize.least_squares (trf; forward differences of {diff_step:g} in log parameters)", "nfev": int(sol.nfev),
                         "replays": replay.n_eval, "status": int(sol.status), "message": str(sol.message),
                         "cost": float(sol.cost), "at_bound": [k for k, a in zip(keys, sol.active_mask, strict=True) if a != 0],
                         "wall_time_s": time.perf_counter() - t_start}
            if sol.status <= 0:
                warnings.warn(f"calibration: least squares did not converge ({sol.message})", RuntimeWarning, stacklevel=2)
            params = params_at(x)
        else:
            params = start
    finally:
        if tmp_owner is not None:
            shutil.rmtree(tmp_owner, ignore_errors=True)

    if comp_doc is not None:
        sel = comp_doc.get("provenance", {}).get("selection", {})
        chosen = next((c for c in sel.get("candidates", []) if c.get("label") == sel.get("chosen")), None)
        if chosen:
            optimizer["compensator_holdout_rmse_rad"] = chosen.get("holdout_rmse")

    for k in keys:
        c = calibrated[k]
        prov[k] = {"source": "calibration",
                   "detail": f"grey-box least squares on the loops of {', '.join(labels)} from {c['start']:.6g}"
                             + (f" ({prov[k]['detail']})" if k in prov else " (base)")}
        for lk in LINKED_KEYS.get(k, ()):
            prov[lk] = {"source": "calibration", "detail": f"scaled with {k} (base ratio kept)"}
    from dhcvt.validation.rig_file import numeric_rig_keys

    for k in numeric_rig_keys(params):
        prov.setdefault(k, {"source": "base", "detail": base_name})
    params = replace_rig_values(params, {}, name=f"calibrated-{base_params.name}",
                                description=f"calibrated from {fr_name} and {len(paths)} loop dataset(s), base {base_name}")
    return CalibrationResult(params, prov, residuals, calibrated, optimizer)


def write_calibration(result: CalibrationResult, out: str | os.PathLike[str]) -> tuple[str, str]:
    """Write the rig file (every key commented with its source, residuals in the header) and a JSON sidecar.

    Returns the two paths: ``out`` and ``out`` with ``.calibration.json`` for its suffix.
    """
    lines = [
        f"DH-CVT rig calibrated by dhcvt calibrate: {result.params.description}",
        "Sources: 'fit' = identified (dhcvt fit friction), 'calibration' = grey-box least squares of the",
        "simulated motor-angle -> sphere-angle loops against the measured ones, 'base' = the base rig file.",
    ]
    for lab, r in result.residuals.items():
        lines.append(f"loop residual {lab}: RMS {math.degrees(r['rms_start_rad']):.4f} deg at the start, "
                     f"{math.degrees(r['rms_final_rad']):.4f} deg calibrated ({r['n_blocks']} blocks of {r['block_s']:g} s)")
    for k, c in result.calibrated.items():
        lines.append(f"calibrated {k}: {c['start']:.6g} -> {c['final']:.6g} (std {c['std']:.2g})")
    if result.optimizer:
        lines.append(f"optimizer: {result.optimizer.get('nfev')} evaluations, {result.optimizer.get('message')}")
    comments = {k: f"{v['source']}: {v['detail']}" for k, v in result.provenance.items()}
    path = write_rig_toml(out, result.params, header="\n".join(lines), comments=comments)
    side = Path(out).with_suffix(".calibration.json")
    tmp = side.with_name(side.name + ".tmp")
    tmp.write_text(json.dumps(result.to_dict(), indent=2, allow_nan=True) + "\n", encoding="utf-8")
    os.replace(tmp, side)
    return path, str(side)
