"""The simulator as a target: the simulator's physics driving the compiled C control step.

:class:`SimTarget` implements :class:`~acquisition.target.executor.TargetExecutor` around the
digital twin (:class:`acquisition.sim.SimRig`'s physics, initial state and seeded read noise).
Software in the loop: :meth:`SimTarget.configure` packs the documents into one layout
(:func:`acquisition.target.layout.pack_documents`) and loads it into the compiled C step
(:class:`acquisition.target.cstep.CStep`, the C the target runs), which the C validator checks
first; each :meth:`SimTarget.run_block` is one call of a compiled loop
(:func:`acquisition.sim.physics.run_sil_block`) that calls the C step for every period through its
address and integrates the physics sub-steps under the torques it commanded. No Python runs per
period, and the control that runs is the C artefact itself.

The plain-Python reference step (:class:`acquisition.target.reference.ReferenceControl`) runs the
same periods instead, with the same physics, when the documents carry a plugged-in object that
has no layout form (a test's own model), when no C compiler is available (a warning names what
to install) or when asked (``force_reference``). :meth:`SimTarget.describe` and
:attr:`SimTarget.control_step` say which one ran and the sha256 of the layout it ran.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np

from dhcvt.acquisition.errors import RigError
from dhcvt.acquisition.rig import RigCommand
from dhcvt.acquisition.sim.physics import run_sil_block
from dhcvt.acquisition.sim.simrig import TRUTH_KEYS as _TRUTH_KEYS
from dhcvt.acquisition.sim.simrig import SimRig
from dhcvt.acquisition.target import layout as K
from dhcvt.acquisition.target.blocks import (
    SAMPLE_DTYPE,
    SETPOINT_DTYPE,
    STATUS_HOLD_FILL,
    TRUTH_FIELDS,
    BlockError,
    check_setpoint_block,
    setpoint_block,
)
from dhcvt.acquisition.target.executor import TargetDocuments
from dhcvt.acquisition.target.reference import (
    FAULT_EXTERNAL,
    ReferenceControl,
    compensator_from_documents,
    fault_text,
)

_COMPILER_WARNED = False
#: A sample row as float64 slots, and the slots of the two torques the physics integrates.
_ROW_FLOATS = SAMPLE_DTYPE.itemsize // 8


def _float_slot(name: str) -> int:
    """The float64 slot of the sample field ``name`` in a row."""
    fields = SAMPLE_DTYPE.fields
    assert fields is not None  # a structured dtype
    return int(fields[name][1]) // 8


_MOTOR_COLUMN = _float_slot("motor_torque_Nm")
_DRIVE_COLUMN = _float_slot("drive_torque_Nm")
#: Rows of read noise drawn at once when a block needs new ones (16 of SimRig's 1024-row draws).
_NOISE_DRAW_ROWS = 16384


def run_recorded_compiled(documents: TargetDocuments, setpoints: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """The compiled C step over recorded set-points and raw counters (n, 3): a sample block.

    The counterpart of :func:`acquisition.target.reference.run_recorded` (the test oracle).
    """
    from dhcvt.acquisition.target.cstep import CStep
    from dhcvt.acquisition.target.layout import pack_documents

    try:
        layout = pack_documents(documents)
    except ValueError as exc:
        raise BlockError(f"run_recorded_compiled: {exc}") from None
    return CStep(layout).run_recorded(setpoints, counts)


class SimTarget:
    """The digital twin with its target-side control (module docstring).

    Parameters
    ----------
    params : RigParams
    seed, encoder_noise, initial_ratio, initial_flywheel_velocity_rad_per_s
        As for :class:`acquisition.sim.SimRig` (same initial state, same read-noise stream).
    force_reference : bool
        Run the plain-Python reference step even when the compiled one could (tests).
    """

    backend = "sim"

    def __init__(self, params: Any, *, seed: int = 0, encoder_noise: bool = True, initial_ratio: float = 0.0,
                 initial_flywheel_velocity_rad_per_s: float = 0.0, force_reference: bool = False) -> None:
        if isinstance(params, SimRig):  # run on an existing rig, from where it is
            self.rig = params
        else:
            self.rig = SimRig(params, seed=seed, encoder_noise=encoder_noise, initial_ratio=initial_ratio,
                              initial_flywheel_velocity_rad_per_s=initial_flywheel_velocity_rad_per_s)
        self.params = self.rig.parameters
        #: Periods the rig had run before :meth:`configure` (t_s = (period_origin + period)·dt).
        self.period_origin = 0
        self.force_reference = bool(force_reference)
        self._documents: TargetDocuments | None = None
        self._reference: ReferenceControl | None = None
        self._cstep: Any = None
        self._why_reference = "not configured"
        self._fault: str | None = "not configured"
        self._next = 0

    # --- TargetExecutor -------------------------------------------------------------------------
    @property
    def period_s(self) -> float:
        return float(self.params.control_period_s)

    @property
    def next_period(self) -> int:
        return self._next

    @property
    def fault(self) -> str | None:
        return self._fault

    @property
    def truth_channels(self) -> tuple[str, ...]:
        """The ``truth_*`` fields this target fills (the simulator's truth; names without the prefix)."""
        return TRUTH_FIELDS

    @property
    def compiled(self) -> bool:
        """Whether the compiled C step runs the control (False: the Python reference step)."""
        return self._cstep is not None

    @property
    def control_step(self) -> dict[str, Any]:
        """What runs the control: ``{"runs": "C" | "python reference", ...}`` with the sha256 of the
        layout the C step validated and runs, or why the reference step runs instead."""
        if self._cstep is not None:
            from dhcvt.acquisition.target.cstep import SOURCES

            return {"runs": "C", "sources": list(SOURCES), "layout_sha256": self._cstep.layout_sha256,
                    "layout_schema": K.SCHEMA_VERSION,
                    "compensator_family": K.FAMILY_NAMES[int(K.header_fields(self._cstep.layout)["family"])]}
        return {"runs": "python reference", "reason": self._why_reference}

    def configure(self, documents: TargetDocuments) -> None:
        if not isinstance(documents, TargetDocuments):
            raise BlockError(f"SimTarget.configure: expected TargetDocuments, got {type(documents).__name__}")
        if abs(float(documents.control["period_s"]) - self.period_s) > 1e-12:
            raise BlockError(
                f"control document: period_s {documents.control['period_s']!r} differs from the target's "
                f"{self.period_s!r} s"
            )
        self._fault = "not configured"
        self._documents = None
        self._reference = None
        self._cstep = self._load_cstep(documents)
        if self._cstep is None:
            self._reference = ReferenceControl(documents)
        else:
            sample = self.rig.read()
            self._obs = np.array([sample.flywheel_counts, sample.load_counts, sample.motor_counts]
                                 + [sample.truth[k] for k in _TRUTH_KEYS], dtype=float)
        self._documents = documents
        self._next = 0
        self.period_origin = int(self.rig._k)
        self._fault = None

    def _load_cstep(self, documents: TargetDocuments) -> Any:
        """The C step loaded with the documents' layout, or None (and why) for the reference step."""
        global _COMPILER_WARNED
        from dhcvt.acquisition.target import cstep

        if self.force_reference:
            self._why_reference = "asked for (force_reference)"
            return None
        if not K.documents_only(documents, compensator_from_documents(documents)):
            self._why_reference = "the documents hold plugged-in objects that have no layout form"
            return None
        bits = [int(e["counter_bits"]) for e in documents.control["encoders"].values()]
        if max(bits) > 62:
            self._why_reference = f"encoder counters of {max(bits)} bits (the C step takes up to 62)"
            return None
        layout = K.pack_documents(documents)
        try:
            step = cstep.CStep(layout)  # the C validator refuses a bad layout: LayoutError (a BlockError)
        except cstep.CompilerNotFoundError as exc:
            self._why_reference = str(exc)
            if not _COMPILER_WARNED:
                _COMPILER_WARNED = True
                warnings.warn(f"{exc}; the simulator runs the Python reference step instead (slower)", stacklevel=3)
            return None
        self._sim_period = step.sim_period_address
        return step

    def _noise_rows(self, n: int) -> np.ndarray:
        """The read noise of the next ``n`` observations, drawn as SimRig draws it."""
        rig = self.rig
        if not rig._noisy:
            return np.zeros((n, 3))
        # the rest of the current draw, then at least _NOISE_DRAW_ROWS new rows in one call, a whole
        # number of SimRig's 1024-row draws (the generator's stream is the same as drawing them one by
        # one); the rows are views of the draw (nothing writes into a drawn block)
        block, pos = rig._noise_block, rig._noise_pos
        have = block.shape[0] - pos
        if n <= have:
            rig._noise_pos = pos + n
            return block[pos: pos + n]
        rows = 1024
        k = -(-max(n - have, _NOISE_DRAW_ROWS) // rows)
        fresh = rig._params.encoder_noise_std_counts * rig._rng.standard_normal((k * rows, 3))
        if have == 0:
            out = fresh[:n]
        else:
            out = np.concatenate([block[pos:], fresh[: n - have]])
        rig._noise_block = fresh
        rig._noise_pos = n - have
        return out

    def run_block(self, setpoints: np.ndarray) -> np.ndarray:
        if self._documents is None:
            raise BlockError("SimTarget.run_block: not configured (call configure(documents) first)")
        if self._fault is not None:
            raise BlockError(f"SimTarget.run_block: the target is in its safe state ({self._fault}); block refused")
        block = check_setpoint_block(setpoints, self._next)
        if block.shape[0] == 0:
            return np.empty(0, dtype=SAMPLE_DTYPE)
        if self._reference is not None:
            return self._run_reference(block)
        return self._run_compiled(block, stop_on_fault=True)

    def run_hold(self, n_periods: int) -> np.ndarray:
        if self._documents is None:
            raise BlockError("SimTarget.run_hold: not configured")
        block = setpoint_block(self._next, int(n_periods))  # MODE_HOLD, drive off
        if self._reference is not None:
            out = self._run_reference(block)
        else:
            out = self._run_compiled(block, stop_on_fault=False)
        out["status"] |= STATUS_HOLD_FILL
        return out

    def enter_safe_state(self, reason: str) -> None:
        try:
            if self._fault is None:
                self._fault = str(reason)
            if self._reference is not None:
                self._reference.enter_safe_state(str(reason))
            elif self._cstep is not None:
                self._cstep.enter_safe_state(FAULT_EXTERNAL)
            self.rig.enter_safe_state()
        except BaseException:  # noqa: BLE001 - must not raise
            pass

    # --- internals ------------------------------------------------------------------------------
    def _run_compiled(self, block: np.ndarray, *, stop_on_fault: bool) -> np.ndarray:
        documents = self._documents
        if documents is None:  # run_block and run_hold refuse an unconfigured target first
            raise BlockError("SimTarget: not configured (call configure(documents) first)")
        rig, step = self.rig, self._cstep
        n = block.shape[0]
        sp = np.ascontiguousarray(block, dtype=SETPOINT_DTYPE)
        out = np.empty(n, dtype=SAMPLE_DTYPE)
        done = run_sil_block(self._sim_period, step.state_address, step.config_address, sp.ctypes.data,
                             SETPOINT_DTYPE.itemsize, out.view(np.float64).reshape(n, _ROW_FLOATS), _MOTOR_COLUMN,
                             _DRIVE_COLUMN, rig._s, rig._p, rig._n_sub, rig._h, rig._q, self._noise_rows(n), self._obs,
                             stop_on_fault)
        if done < 0:
            k = -done
            rig._k += k
            self._next += k
            self._fault = f"simulator state became non-finite at t = {rig.t_s:.4f} s (numerical blow-up)"
            raise RigError(f"SimTarget: {self._fault}")
        rig._k += done
        self._next += done
        obs = self._obs
        rig._sample = rig._sample_of((obs[0], obs[1], obs[2]), tuple(obs[3:].tolist()))
        if step.ci[K.CI_SAFE] != 0 and self._fault is None:
            self._fault = fault_text(int(step.ci[K.CI_FAULT]), float(step.cf[K.CF_FAULT_VALUE]),
                                     float(step.cf[K.CF_HOLD]), documents.control, self._next - 1)
        return out[:done] if done < n else out

    def _run_reference(self, block: np.ndarray) -> np.ndarray:
        rig, ctl = self.rig, self._reference
        assert ctl is not None  # the reference path runs configured
        n = block.shape[0]
        out = np.empty(n, dtype=SAMPLE_DTYPE)
        done = 0
        for k in range(n):
            sample = rig.read()
            was_safe = ctl.safe
            row = ctl.step(block[k], sample.flywheel_counts, sample.load_counts, sample.motor_counts)
            values = row + tuple(sample.truth[key] for key in _TRUTH_KEYS)
            out[k] = values
            rig.write(RigCommand(float(row[8]), float(row[9])))
            rig.advance()
            self._next += 1
            done = k + 1
            if not was_safe and ctl.safe:
                if self._fault is None:
                    self._fault = ctl.fault
                break
        return out[:done]

    def describe(self) -> dict[str, Any]:
        d = self.rig.describe()
        d["target"] = "SimTarget"
        if self._documents is not None:  # what runs is known once configured
            d["control_step"] = self.control_step
        return d

    def close(self) -> None:
        self.rig.close()

