"""
Import a 20-sim 4C log, fit friction and hysteresis, export the 20-sim DLL
==========================================================================

A log from another tool reaches the fits through ``dhcvt datasets import`` and a *column map*
(a TOML file that says which column is which channel, in what unit). For a 20-sim 4C CSV export,
``preset = "20sim-4c"`` fills in the export's layout (one header line of quoted names, ``time``
first in seconds, signals named by their model path with backslashes), so the map only names the
columns.

No real 4C log of the rig is shipped, so this tutorial first writes two logs in that layout from
the shipped reference datasets (a spin-down and a staircase on the simulated ``as-built`` rig).
With a log of your own, start at the second step.
"""

# %%
# Two logs in the 4C layout
# -------------------------
# Encoder counts, the drill's torque, the motor set-point and the ratio reference, under
# hierarchical names as 4C writes them.
import json
import os
import tempfile
from importlib.resources import files
from pathlib import Path

import matplotlib.pyplot as plt

from dhcvt.cli import main
from dhcvt.datasets import read_dataset


def dhcvt(argv: list[str]) -> None:
    """Run one ``dhcvt`` command line; stop the tutorial if it fails."""
    if main(argv) != 0:
        raise RuntimeError("dhcvt " + " ".join(argv) + " failed")


QUICK = os.environ.get("DHCVT_DOCS_QUICK", "0") == "1"
work = Path(tempfile.mkdtemp(prefix="dhcvt-tutorial-"))
reference = files("dhcvt.datasets") / "reference"
rig_toml = files("dhcvt.acquisition") / "rigs" / "as-built.toml"
names_4c = {
    "t_s": "time",
    "flywheel_counts": "DHCVT\\Sensors\\ENC_FLY",
    "load_counts": "DHCVT\\Sensors\\ENC_LOAD",
    "motor_counts": "DHCVT\\Sensors\\ENC_MOT",
    "drive_torque_Nm": "DHCVT\\Drill\\tau",
    "motor_angle_cmd_rad": "RatioController\\motor_setpoint",
    "ratio_desired": "RatioController\\ratio_reference",
}
for name in ("spin-down", "staircase"):
    data = read_dataset(reference / f"{name}-as-built").data
    log = data[list(names_4c)].rename(columns=names_4c)
    log.to_csv(work / f"{name}-4c.csv", index=False, quoting=1)  # quoting=1: every field quoted
print((work / "spin-down-4c.csv").read_text().splitlines()[0])

# %%
# The column map, and the import
# ------------------------------
# A ``source`` may give the whole model path or only its last part when that is unique in the
# log. Encoders say their resolution; the rig file (``--rig``) gives what a log does not carry:
# inertias, the eq. 5.1 ratio map, the motor-to-sphere reduction.
experiments = {"spin-down": "spin-down", "staircase": "sweep"}
for name, experiment in experiments.items():
    (work / f"{name}-map.toml").write_text(f"""
preset = "20sim-4c"

[experiment]
name = "{experiment}"

[encoders.flywheel]
source = 'ENC_FLY'
unit = "counts"
counts_per_rev = 2000
counter_bits = 32

[encoders.load]
source = 'ENC_LOAD'
unit = "counts"
counts_per_rev = 2000
counter_bits = 32

[encoders.motor]
source = 'ENC_MOT'
unit = "counts"
counts_per_rev = 2000
counter_bits = 32

[columns.drive_torque_Nm]
source = 'tau'

[columns.motor_angle_cmd_rad]
source = 'motor_setpoint'

[columns.ratio_desired]
source = 'ratio_reference'
""")
    dhcvt(["datasets", "import", str(work / f"{name}-4c.csv"), "--map", str(work / f"{name}-map.toml"),
           "--rig", str(rig_toml), "--out", str(work / name)])

# %%
# ``dhcvt datasets show`` lists what the import found: the segments (spin-ups, coasts, steps)
# come from the signals, since a foreign log carries no plan markers.
dhcvt(["datasets", "show", str(work / "spin-down")])

# %%
# Friction from the coast-downs
# -----------------------------
# The coasts are fitted with Coulomb + viscous friction at the input (report §4.8); the
# document gives each term with its 95 % interval.
dhcvt(["fit", "friction", str(work / "spin-down"), "--out", str(work / "friction.json"), "--no-figures"])
friction = json.loads((work / "friction.json").read_text())
print(json.dumps(friction, indent=1)[:1200])

# %%
# Hysteresis from the staircase
# -----------------------------
# Motor angle to sphere angle, the tail of the log held out for the model choice. The staircase
# log was imported as a ``sweep``: every sample with a measured ratio counts, not only the
# settled steps.
dhcvt(["fit", "hysteresis", str(work / "staircase"), "--out", str(work / "compensator.json")]
      + (["--model", "pi", "--n-operators", "8"] if QUICK else []))

# %%
# The figure the fit saved beside its document: measured and modelled loop.
figures = sorted(work.glob("compensator*.png")) + sorted(work.glob("*hysteresis*.png"))
if figures:
    fig, ax = plt.subplots(figsize=(7, 4.5), layout="constrained")
    ax.imshow(plt.imread(figures[0]))
    ax.set_axis_off()

# %%
# The 20-sim static DLL
# ---------------------
# ``dhcvt export --20sim DIR`` writes the compensator's C source, a wrapper with the function
# 20-sim calls, and the SIDOPS lines that call it. Build the DLL with the command in the
# wrapper's first comment; the call advances the compensator's state only on major steps.
dhcvt(["export", str(work / "compensator.json"), "--20sim", str(work / "20sim"),
       "--friction", str(work / "friction.json")])
for path in sorted((work / "20sim").iterdir()):
    print(path.name)
print((work / "20sim" / "dhcvt_comp.sidops").read_text())
