"""``dhcvt export COMP.json --c DIR | --20sim DIR | --target-c DIR [--friction F.json]``: C source.

``--c DIR``: the compensator, header + ``.c`` file (no dynamic allocation; :func:`hysteresis.write_c`).
``--20sim DIR``: the same plus a 20-sim static DLL wrapper (``int dhcvt_step(double *inarr, int
inputs, double *outarr, int outputs, int major)``, ``Initialize``/``Terminate``; the state advances
only when ``major`` is 1) and the SIDOPS lines that call it (:mod:`hysteresis.codegen_20sim`);
with ``--friction`` the input-friction feed-forward of ``dhcvt fit friction`` is its second output.
``--target-c DIR``: the whole target-side control (servo, torque abstraction, ratio controller with
any compensator, drill and input-motor friction feed-forward, interlocks) as portable C99, the same
C the simulator runs, with this compensator, the friction document (``--friction``) and the rig's
control parameters (``--rig``) packed into ``dhcvt_layout.bin``, which the step loads and checks at
run time, plus a replay tool (:mod:`acquisition.target.cexport`); the build line is printed.
"""

from __future__ import annotations

import argparse
import os

COMMAND = ("export",)
HELP = ("export a compensator document as C source, as a 20-sim static DLL source with its SIDOPS call, "
        "or inside the target's control in C")


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("compensator", metavar="COMP.json", help="compensator document")
    parser.add_argument("--c", metavar="DIR", dest="c_dir", help="directory for <prefix>.h and <prefix>.c")
    parser.add_argument("--20sim", metavar="DIR", dest="sim20_dir",
                        help="directory for the 20-sim static DLL sources and <prefix>.sidops")
    parser.add_argument("--target-c", metavar="DIR", dest="target_dir",
                        help="directory for the target-side control in C and the documents packed into its layout file")
    parser.add_argument("--friction", metavar="FRICTION.json",
                        help="--20sim / --target-c: friction (dhcvt fit friction) for the input-motor feed-forward")
    parser.add_argument("--friction-fraction", type=float, default=1.0,
                        help="--20sim / --target-c: share of the identified friction to offset (default: 1)")
    parser.add_argument("--rig", default="as-built",
                        help="--target-c: rig parameters (as-built, as-simulated or FILE.toml; default: as-built)")
    parser.add_argument("--prefix", default="dhcvt_comp", help="C symbol and file prefix (default: dhcvt_comp)")
    parser.add_argument("--function", default="dhcvt_step", help="--20sim: exported function name (default: dhcvt_step)")


def _friction_terms(path: str, fraction: float):
    import json

    from dhcvt import hysteresis

    try:
        doc = json.loads(open(path, encoding="utf-8").read())
    except FileNotFoundError:
        raise ValueError(f"{path}: friction file missing") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON ({exc})") from None
    section = doc.get("input") if isinstance(doc, dict) else None
    if not isinstance(section, dict):
        raise ValueError(f"{path}: key 'input' missing; expected the input friction of 'dhcvt fit friction'")
    for key in ("coulomb_torque_Nm", "viscous_Nm_s_per_rad"):
        if not isinstance(section.get(key), (int, float)):
            raise ValueError(f"{path}: key 'input.{key}' missing; expected a number")
    return hysteresis.FrictionFeedForwardTerms(max(float(section["coulomb_torque_Nm"]), 0.0),
                                               max(float(section["viscous_Nm_s_per_rad"]), 0.0), fraction=fraction)


def _target_c(args: argparse.Namespace) -> tuple[list[str], str]:
    from dhcvt.acquisition.plan import RigInfo
    from dhcvt.acquisition.plans import make_plan
    from dhcvt.acquisition.rig_params import load_rig_params
    from dhcvt.acquisition.target.cexport import build_command, write_target_c

    params = load_rig_params(args.rig)
    plan = make_plan("cpa", compensator=args.compensator, input_friction=args.friction,
                     input_friction_fraction=args.friction_fraction)
    documents = plan.begin(RigInfo(params.control_period_s, params.encoders, params))
    paths = write_target_c(args.target_dir, documents)
    return paths, " ".join(build_command(args.target_dir, "dhcvt_target_replay"))


def run(args: argparse.Namespace) -> int:
    from dhcvt import hysteresis

    if not args.c_dir and not args.sim20_dir and not args.target_dir:
        raise ValueError("nothing to export: give --c DIR, --20sim DIR and/or --target-c DIR")
    if args.friction and not (args.sim20_dir or args.target_dir):
        raise ValueError("--friction goes with --20sim DIR or --target-c DIR (the plain C export holds the compensator only)")
    doc = hysteresis.load_compensator(args.compensator)
    paths = []
    if args.c_dir:
        paths += hysteresis.write_c(
            args.c_dir, doc.inverse, prefix=args.prefix, input_name=doc.input_name, output_name=doc.output_name
        )
    if args.sim20_dir:
        friction = _friction_terms(args.friction, args.friction_fraction) if args.friction else None
        files = hysteresis.generate_20sim_dll(doc.inverse, friction=friction, prefix=args.prefix,
                                              function=args.function, dll_name=f"{args.prefix}.dll",
                                              input_name=doc.input_name, output_name=doc.output_name)
        os.makedirs(args.sim20_dir, exist_ok=True)
        for name, text in files.items():
            path = os.path.join(args.sim20_dir, name)
            with open(path, "w", encoding="utf-8") as fh:
                fh.write(text)
            paths.append(path)
    build = None
    if args.target_dir:
        target_paths, build = _target_c(args)
        paths += target_paths
    for path in paths:
        print(f"wrote {path}")
    if build:
        print(f"build: {build}")
    return 0
