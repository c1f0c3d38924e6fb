"""Real-time factor of the simulated DH-CVT rig (simulated seconds per wall-clock second).

Run: ``python benchmarks/bench_sim.py [--seconds 60] [--repeat 3]``

Measured in the same run, best of ``--repeat``:

1. physics alone: the compiled kernel for all control periods in one call (open-loop torques);
2. SimRig under a simple controller (PD on the motor encoder, hand drill for the first 6 s),
   one Python ``read/write/advance`` per 1 kHz period, as the run loop drives it;
3. the same Python loop against a stub rig that does no physics (the loop's own overhead);
4. the CPA plan (``acquisition.plans``, 10 s of table 5.1 then the motion phase) through the
   in-memory driver with the control on the target: plan set-point blocks, one call per block of
   the simulator's compiled loop, which calls the compiled C control step every period and runs
   the physics under its torques (software in the loop, ``acquisition.target.cstep``);
5. the same plan with the Python reference step (the definition, what runs without a compiler);
6. the same as 4 through the run loop into a crash-safe dataset (CSV writer, host interlocks),
   the time of ``run_plan`` (each run a new dataset directory; they are deleted after the timing);
7. physics alone on the CPA's own regime: the torques run 4 applied, replayed open loop in one
   kernel call from the same initial state (what 4 costs beyond its physics is the control step,
   the observation and the host's block work);
8. the compiled control step alone on the CPA's own set-points and encoder counts, replayed in
   one C call (``CStep.run_recorded``): with 7, what 4 costs beyond the physics and the control
   step is the observation, the loop and the host's block work;
9. the same as 6 with no truth channels logged (``truth_channels=()``: 16 columns instead of 36,
   the columns a real rig logs): what the dataset costs per column;
10. the dataset's own work on the CPA's rows, each alone: the compiled CSV formatter on the rows
    of 6 in its blocks of 1000 (all 36 columns), and the SHA-256 of those bytes (the writer hashes
    what it writes).

It prints each real-time factor by wall and by CPU time (the process's, every thread counted),
the ratios between them, so the numbers can be compared across machines (absolute times drift on
a shared machine), the machine's load (1-minute load average against its cores, before and after)
and the requirement's two figures: CPA with the control in process at 1000x real time or more in
memory and 300x or more into a dataset.
"""

from __future__ import annotations

import argparse
import hashlib
import math
import os
import time

import numpy as np

from dhcvt.acquisition.rig import RigCommand, RigSample
from dhcvt.acquisition.rig_params import load_rig_params
from dhcvt.acquisition.sim import SimRig
from dhcvt.acquisition.sim import physics as ph
from dhcvt.acquisition.sim.testing import MotorAnglePD


def best_of(repeat: int, fn) -> tuple[float, float]:
    """Best wall time and best process CPU time of ``repeat`` calls, s.

    On a shared machine the wall time includes waiting for a core; the CPU time does not.
    """
    best_wall = best_cpu = math.inf
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        best_wall = min(best_wall, time.perf_counter() - t0)
        best_cpu = min(best_cpu, time.process_time() - c0)
    return best_wall, best_cpu


def machine_load() -> str:
    """The 1-minute load average against the cores (a load above the cores: processes wait for one)."""
    cores = os.cpu_count() or 1
    try:
        load = os.getloadavg()[0]
    except OSError:  # not on this platform
        return f"{cores} cores, load average not available"
    return f"{cores} cores, load average {load:.2f} (1 min; {load / cores:.0%} of the cores)"


def command_profile(n: int) -> tuple[np.ndarray, np.ndarray]:
    k = np.arange(n)
    motor_cmd_rad = 20.0 * np.sin(2 * math.pi * k / 8000.0)  # ±20 rad motor, 8 s period
    drive_Nm = np.where(k < 6000, 1.0, 0.0)  # hand drill for 6 s, then coast
    return motor_cmd_rad, drive_Nm


class ReferenceStepRig:
    """A SimRig whose target runs the Python reference step instead of the compiled one."""

    def __init__(self, rig: SimRig) -> None:
        self._rig = rig

    def target(self):
        from dhcvt.acquisition.target.sim_target import SimTarget

        return SimTarget(self._rig, force_reference=True)

    def __getattr__(self, name: str):
        return getattr(self._rig, name)


class StubRig:
    """Same interface, no physics: measures the Python loop's own cost."""

    def __init__(self, params) -> None:
        self.control_period_s = params.control_period_s
        self.encoders = params.encoders
        self._sample = RigSample(0.0, 0, 0, 0, {})
        self._command = RigCommand()

    def read(self) -> RigSample:
        return self._sample

    def write(self, command: RigCommand) -> None:
        self._command = command

    def advance(self) -> None:
        pass


def python_loop(rig, motor_cmd_rad: np.ndarray, drive_Nm: np.ndarray) -> None:
    pd = MotorAnglePD(rig.encoders["motor"], rig.control_period_s)
    for k in range(motor_cmd_rad.shape[0]):
        s = rig.read()
        u = pd.torque_Nm(motor_cmd_rad[k], s.motor_counts)
        rig.write(RigCommand(motor_torque_Nm=u, drive_torque_Nm=drive_Nm[k]))
        rig.advance()


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="simulated time per run, s")
    ap.add_argument("--repeat", type=int, default=3, help="runs per measurement (best is kept)")
    ap.add_argument("--rig", default="as-built")
    args = ap.parse_args(argv)

    params = load_rig_params(args.rig)
    n = int(round(args.seconds / params.control_period_s))
    motor_cmd_rad, drive_Nm = command_profile(n)
    physics_rate = params.physics_steps_per_control / params.control_period_s
    print(f"rig {params.name}: {args.seconds:g} s simulated, physics {physics_rate:.0f} Hz, control "
          f"{1 / params.control_period_s:.0f} Hz, best of {args.repeat}")
    load_before = machine_load()
    print(f"machine: {load_before}")
    bench_wall, bench_cpu = time.perf_counter(), time.process_time()

    # compile / load the kernel cache outside the timings
    warm = SimRig(params, encoder_noise=False)
    rec = np.zeros((10, ph.N_STATE))
    ph.run_open_loop(warm.state_array(), warm._p, np.zeros(10), np.zeros(10), warm._n_sub, warm._h, rec)

    # 1. physics alone: torques recorded from a closed-loop run, replayed open loop in one call
    rig = SimRig(params, encoder_noise=False)
    torques = np.empty(n)
    pd = MotorAnglePD(rig.encoders["motor"], rig.control_period_s)
    for k in range(min(n, 20000)):
        s = rig.read()
        torques[k] = pd.torque_Nm(motor_cmd_rad[k], s.motor_counts)
        rig.write(RigCommand(motor_torque_Nm=torques[k], drive_torque_Nm=drive_Nm[k]))
        rig.advance()
    if n > 20000:
        torques[20000:] = np.resize(torques[:20000], n - 20000)
    record = np.zeros((n, ph.N_STATE))

    def physics_only():
        r = SimRig(params, encoder_noise=False)
        ph.run_open_loop(r.state_array(), r._p, torques, drive_Nm, r._n_sub, r._h, record)

    t_phys = best_of(args.repeat, physics_only)

    # 2. SimRig through the Rig protocol under the PD
    t_rig = best_of(args.repeat, lambda: python_loop(SimRig(params, encoder_noise=True, seed=1), motor_cmd_rad, drive_Nm))

    # 3. Python loop overhead alone
    t_stub = best_of(args.repeat, lambda: python_loop(StubRig(params), motor_cmd_rad, drive_Nm))

    rows = [("physics alone (one kernel call)", t_phys), ("SimRig + PD (Python loop at 1 kHz)", t_rig),
            ("Python loop on a stub rig", t_stub)]

    # 4./5. CPA plan through the in-memory driver: the compiled C step (one compiled loop call per
    # block of set-points, physics and C step in it) against the Python reference step
    from dhcvt.acquisition.plans import make_plan
    from dhcvt.acquisition.plans.driver import drive_plan

    cpa_seconds = args.seconds

    def cpa(rig_of):
        def run():
            plan = make_plan("cpa", motion_time_s=max(1.0, cpa_seconds - 10.0))
            drive_plan(rig_of(), plan, max_duration_s=cpa_seconds)
        return run

    new_rig = lambda: SimRig(params, encoder_noise=True, seed=1)  # noqa: E731
    old_rig = lambda: ReferenceStepRig(SimRig(params, encoder_noise=True, seed=1))  # noqa: E731
    cpa(new_rig)()  # compile / load the caches outside the timing
    frame = drive_plan(new_rig(), make_plan("cpa", motion_time_s=max(1.0, cpa_seconds - 10.0)),
                       max_duration_s=cpa_seconds)
    cpa_motor_Nm = frame["motor_torque_Nm"].to_numpy(dtype=float).copy()
    cpa_drive_Nm = frame["drive_torque_Nm"].to_numpy(dtype=float).copy()
    cpa_record = np.zeros((cpa_motor_Nm.shape[0], ph.N_STATE))

    def physics_of_cpa():
        r = new_rig()
        ph.run_open_loop(r.state_array(), r._p, cpa_motor_Nm, cpa_drive_Nm, r._n_sub, r._h, cpa_record)

    t_phys_cpa = best_of(args.repeat, physics_of_cpa)

    from dhcvt.acquisition.plan import RigInfo
    from dhcvt.acquisition.target.cstep import CStep
    from dhcvt.acquisition.target.host import stream_plan
    from dhcvt.acquisition.target.sim_target import SimTarget

    recorder = SimTarget(new_rig())
    info = RigInfo(control_period_s=params.control_period_s, encoders=params.encoders, parameters=params)
    pairs = list(stream_plan(recorder, make_plan("cpa", motion_time_s=max(1.0, cpa_seconds - 10.0)), info,
                             max_periods=cpa_motor_Nm.shape[0]))
    cpa_setpoints = np.concatenate([sp for sp, _ in pairs])
    cpa_samples = np.concatenate([sa for _, sa in pairs])
    cpa_counts = np.stack([cpa_samples[k] for k in ("flywheel_counts", "load_counts", "motor_counts")], axis=1)
    replay = CStep(recorder._cstep.layout)
    replay_out = np.zeros(cpa_setpoints.shape[0], dtype=cpa_samples.dtype)

    def control_of_cpa():
        replay.reset()
        replay.run_recorded(cpa_setpoints, cpa_counts, replay_out)

    t_ctl_cpa = best_of(args.repeat, control_of_cpa)
    t_cpa = best_of(args.repeat, cpa(new_rig))
    t_cpa_old = best_of(1, cpa(old_rig))
    rows.append(("CPA via drive_plan, compiled C step (SIL)", t_cpa))
    rows.append(("CPA via drive_plan, Python reference step", t_cpa_old))

    # 6. the same through the run loop into a crash-safe dataset (CSV writer, interlocks)
    import tempfile
    from pathlib import Path

    from dhcvt.acquisition.run_loop import run_plan

    # each run writes a new dataset; the datasets are deleted after the timing (removing a directory
    # is not part of writing it)
    with tempfile.TemporaryDirectory() as tmp:
        runs = iter(range(args.repeat))

        def cpa_dataset():
            plan = make_plan("cpa", motion_time_s=max(1.0, cpa_seconds - 10.0))
            run_plan(new_rig(), plan, Path(tmp) / f"cpa-{next(runs)}", progress=False, max_duration_s=cpa_seconds)

        t_cpa_ds = best_of(args.repeat, cpa_dataset)

        def cpa_dataset_no_truth():
            plan = make_plan("cpa", motion_time_s=max(1.0, cpa_seconds - 10.0))
            run_plan(new_rig(), plan, Path(tmp) / f"cpa-16-{next(runs)}", progress=False, max_duration_s=cpa_seconds,
                     truth_channels=())

        runs = iter(range(args.repeat))
        t_cpa_ds16 = best_of(args.repeat, cpa_dataset_no_truth)
        data_csv = (Path(tmp) / "cpa-0" / "data.csv").read_bytes()

    # 10. the dataset's own work alone: the compiled formatter on the CPA's rows (blocks of 1000, the
    # run loop's), and SHA-256 of the bytes written
    from dhcvt.datasets import csv_format

    table = np.column_stack([frame[c].to_numpy(dtype=float) for c in frame.columns])
    kinds = csv_format.cell_kinds(tuple(frame.columns))
    csv_format.format_block(table[:10], kinds)  # load the formatter outside the timing
    t_format = best_of(args.repeat, lambda: [csv_format.format_block(table[i:i + 1000], kinds)
                                             for i in range(0, table.shape[0], 1000)])
    t_hash = best_of(args.repeat, lambda: hashlib.sha256(data_csv).digest())
    rows.append(("CPA via run_plan into a dataset (target path)", t_cpa_ds))
    rows.append(("  the same, no truth channels (16 columns)", t_cpa_ds16))
    rows.append(("  compiled CSV formatter alone on its 36 columns", t_format))
    rows.append(("  SHA-256 alone of its data.csv", t_hash))
    rows.append(("physics alone on the CPA's torques (one call)", t_phys_cpa))
    rows.append(("C control step alone on the CPA's counts", t_ctl_cpa))

    for label, (wall, cpu) in rows:
        print(f"  {label:<50s} wall {wall:7.3f} s ({args.seconds / wall:7.1f}x)   "
              f"cpu {cpu:7.3f} s ({args.seconds / cpu:7.1f}x real time)")
    (_, c_phys), (_, c_rig), (_, c_stub) = t_phys, t_rig, t_stub
    sub_steps_cpa = cpa_motor_Nm.shape[0] * params.physics_steps_per_control
    print(f"  physics per sub-step (cpu): {c_phys / (n * params.physics_steps_per_control) * 1e9:.0f} ns; "
          f"on the CPA's regime {t_phys_cpa[1] / sub_steps_cpa * 1e9:.0f} ns")
    print(f"  ratio physics-alone RTF / SimRig-loop RTF (cpu):   {c_rig / c_phys:6.1f}")
    print(f"  share of the SimRig loop spent outside the kernel: {1 - c_phys / c_rig:6.1%}")
    print(f"  stub-loop overhead / physics time (cpu):           {c_stub / c_phys:6.2f}")
    print(f"  CPA C step RTF / Python reference RTF (cpu):       {t_cpa_old[1] / t_cpa[1]:6.1f}")
    print(f"  CPA C step RTF / Python reference RTF (wall):      {t_cpa_old[0] / t_cpa[0]:6.1f}")
    print(f"  CPA target path / physics alone (cpu):             {t_cpa[1] / c_phys:6.2f}")
    print(f"  CPA in memory / physics on its own torques (cpu):  {t_cpa[1] / t_phys_cpa[1]:6.2f}")
    outside = t_cpa[1] - t_phys_cpa[1] - t_ctl_cpa[1]
    periods = cpa_motor_Nm.shape[0]
    print(f"  CPA in memory beyond physics and control step (cpu): {outside * 1e3:6.1f} ms "
          f"(control step {t_ctl_cpa[1] / periods * 1e9:.0f} ns a period)")
    per_period = {label: (t[1] - t_cpa[1]) / periods * 1e6 for label, t in
                  (("36 columns", t_cpa_ds), ("16 columns", t_cpa_ds16))}
    print(f"  into a dataset beyond in memory (cpu): {per_period['36 columns']:.2f} us a period at 36 columns "
          f"({len(data_csv) / periods:.0f} bytes a row), {per_period['16 columns']:.2f} at 16; of it the "
          f"formatter {t_format[1] / periods * 1e6:.2f} and SHA-256 {t_hash[1] / periods * 1e6:.2f} at 36")
    print(f"machine: {machine_load()} after; this bench used {(time.process_time() - bench_cpu) / (time.perf_counter() - bench_wall):.0%} "
          "of a core on average (wall time counts the waits for a core, CPU time does not)")
    print("requirement: CPA with the control in process >= 1000x real time in memory, >= 300x into a dataset")
    for label, (wall, cpu), need in (("in memory", t_cpa, 1000.0), ("into a dataset", t_cpa_ds, 300.0)):
        rtf_wall, rtf_cpu = args.seconds / wall, args.seconds / cpu
        print(f"  {label:<15s} {rtf_wall:7.1f}x (wall) {'meets' if rtf_wall >= need else 'misses'} it, "
              f"{rtf_cpu:7.1f}x (cpu) {'meets' if rtf_cpu >= need else 'misses'} it")

if __name__ == "__main__":
    main()
