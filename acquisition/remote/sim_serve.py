"""The simulator as a protocol-v2 target: ``acquisition.target.sim_target.SimTarget`` behind :class:`TargetServer`.

What ``dhcvt serve-sim`` runs. Every session (HELLO) gets a fresh ``SimTarget`` with the served
rig and seed, exactly as ``--backend sim`` builds it in process, so the target-side control is the
same compiled C step on both paths. The uploaded documents (``control``, ``compensator``,
``friction``: JSON) become the target's :class:`~acquisition.target.executor.TargetDocuments` at
START; the uploaded ``layout`` (the same documents packed by the host) is checked first by the C
step's validator and must be the packing of those documents. A missing control document, an
invalid one or a refused layout is a ``document`` fault; the START reply echoes the sha256 of every
document loaded.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from dhcvt.acquisition.remote.server import TargetServer


class ServedSimTarget:
    """A ``SimTarget`` with what the transport asks of an executor (dtypes, describe)."""

    def __init__(self, params: Any, *, seed: int = 0, rig_name: str = "as-built") -> None:
        from dhcvt.acquisition.target.blocks import SAMPLE_DTYPE, SETPOINT_DTYPE
        from dhcvt.acquisition.target.sim_target import SimTarget

        self._target = SimTarget(params, seed=seed)
        self._params = params
        self._seed = int(seed)
        self._rig_name = str(rig_name)
        self.setpoint_dtype: np.dtype = SETPOINT_DTYPE
        self.sample_dtype: np.dtype = SAMPLE_DTYPE

    @property
    def period_s(self) -> float:
        return float(self._target.period_s)

    @property
    def next_period(self) -> int:
        return int(self._target.next_period)

    @property
    def fault(self) -> str | None:
        return self._target.fault

    @property
    def target(self) -> Any:
        """The wrapped ``SimTarget`` (tests inspect it)."""
        return self._target

    def configure(self, documents: Any) -> None:
        self._target.configure(documents)

    @property
    def control_step(self) -> dict[str, Any]:
        """What runs the control (the compiled C step and the sha256 of its layout; SimTarget.control_step)."""
        return self._target.control_step

    def run_block(self, setpoints: np.ndarray) -> np.ndarray:
        return self._target.run_block(setpoints)

    def run_hold(self, n_periods: int) -> np.ndarray:
        return self._target.run_hold(n_periods)

    def enter_safe_state(self, reason: str) -> None:
        self._target.enter_safe_state(reason)

    def describe(self) -> dict[str, Any]:
        return {
            "identity": f"serve-sim SimTarget({self._params.name})",
            "backend": "sim",
            "seed": self._seed,
            "rig": self._rig_name,
            "executor": "dhcvt.acquisition.target.sim_target.SimTarget",
            "parameters": self._params.to_dict(),
            "encoders": {name: {"counts_per_rev": spec.counts_per_rev, "counter_bits": spec.counter_bits}
                         for name, spec in self._params.encoders.items()},
        }


def target_documents(parsed: Mapping[str, Any]) -> Any:
    """The uploaded JSON documents as the target's ``TargetDocuments`` (a control document is required)."""
    from dhcvt.acquisition.target.executor import TargetDocuments

    if "control" not in parsed:
        raise ValueError("no control document uploaded; the host uploads it (kind 'control') before START")
    return TargetDocuments(control=parsed["control"], compensator=parsed.get("compensator"),
                           friction=parsed.get("friction"))


def sim_target_server(*, rig: str = "as-built", seed: int = 0, warm_up: bool = True, **server_kwargs: Any
                      ) -> TargetServer:
    """A :class:`TargetServer` serving fresh ``SimTarget`` s of ``rig`` and ``seed``.

    ``warm_up`` runs one block once before serving, so that the compiled kernels are ready before
    the first session's clock starts.
    """
    from dhcvt.acquisition.rig_params import load_rig_params

    params = load_rig_params(rig)

    def factory() -> ServedSimTarget:
        return ServedSimTarget(params, seed=seed, rig_name=rig)

    if warm_up:
        from dhcvt.acquisition.target.blocks import setpoint_block
        from dhcvt.acquisition.target.documents import control_document

        t = factory()
        t.configure(target_documents({"control": control_document(params)}))
        t.run_block(setpoint_block(0, 10))
        t.run_hold(10)
    server_kwargs.setdefault("identity", f"serve-sim SimTarget({params.name}, seed {seed})")
    return TargetServer(factory, documents_builder=target_documents, **server_kwargs)


__all__ = ["ServedSimTarget", "sim_target_server", "target_documents"]
