"""``dhcvt datasets show DATASET``: metadata, columns, rig keys and segments of one dataset.

The segments are the plan's phases or, in a log without plan markers, those found from the
signals (coasts, spin-ups, steps and sweeps of the motor reference, CPA phases;
:mod:`dhcvt.ident.segments`).
"""

from __future__ import annotations

import argparse
import json

COMMAND = ("datasets", "show")
HELP = "show a dataset's metadata, columns, rig keys, segments (coasts, steps, ...) and validation result"


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dataset", metavar="DATASET", help="dataset directory")
    parser.add_argument("--json", action="store_true", help="print meta.json as it is")


def run(args: argparse.Namespace) -> int:
    from dhcvt.datasets.dataset import STATUS_RUNNING, column_unit, read_dataset, read_meta

    meta = read_meta(args.dataset)
    if args.json:
        print(json.dumps(meta, indent=2))
        return 0
    incomplete = meta["status"] == STATUS_RUNNING
    ds = read_dataset(args.dataset, allow_incomplete=incomplete)
    t = ds.data["t_s"]
    software = meta.get("software", {})
    lines = [
        f"dataset      {ds.path}",
        f"experiment   {ds.experiment}  {json.dumps(ds.parameters, sort_keys=True)}",
        f"status       {meta['status']}" + (f"  reason: {meta.get('reason')}" if meta.get("reason") else ""),
        f"rows         {len(ds.data)}" + (f"  t_s {t.iloc[0]:.3f} … {t.iloc[-1]:.3f} s" if len(t) else ""),
        "period       " + ("unknown" if ds.control_period_s is None else f"{ds.control_period_s:.6g} s"),
        f"backend      {meta['rig']['backend']}  seed {meta.get('seed')}  rig hash {meta['rig'].get('parameter_hash')}",
        f"software     {software.get('name')} {software.get('version')}  commit {software.get('git_commit')}"
        + ("  (dirty)" if software.get("git_dirty") else ""),
        f"started      {meta['start_time_utc']}  ended {meta.get('end_time_utc')}",
        "encoders     " + (", ".join(f"{n}: {e['counts_per_rev']} counts/rev, {e['counter_bits']} bit"
                                     for n, e in meta["encoders"].items())
                           or "none (the log carries no encoder counts)"),
        "checksum     " + ("not yet written (run did not finish; 'dhcvt datasets recover' closes it)"
                           if incomplete else f"sha256 {meta['data_sha256']} OK"),
    ]
    imported = meta.get("import")
    if isinstance(imported, dict):
        lines += _import_lines(imported)
    target_run = meta.get("target_run")
    if isinstance(target_run, dict):
        from dhcvt.acquisition.remote.client import describe_target_run

        lines += [f"target       {line}" for line in describe_target_run(target_run)]
    lines.append("columns")
    for name in ds.data.columns:
        lines.append(f"  {name:<40} {column_unit(name)}")
    params = meta["rig"].get("parameters")
    if isinstance(params, dict):
        from dhcvt.datasets.rig_description import apply_rig_description

        sources = apply_rig_description(ds, None).meta["rig"]["parameter_sources"]
        given = [k for k in sources if not k.startswith("encoders.")]
        lines.append("rig keys     " + (", ".join(given) if given else "none of those identification reads"))
    else:
        lines.append("rig keys     none recorded (give a partial rig file with --rig FILE.toml)")
    from dhcvt.ident.segments import describe_segments, segments_of_dataset

    segments = segments_of_dataset(ds.without_truth())
    lines.append(f"segments     {len(segments)}" + ("" if segments else " (none found)"))
    lines += [f"  {line}" for line in describe_segments(segments)]
    print("\n".join(lines))
    return 0


def _import_lines(record: dict) -> list[str]:
    """The import record of a foreign log: source, sampling, skipped lines, dropped rows, gaps, runs."""
    out = [f"imported     {record.get('source_file')}  (map {record.get('map_file')})"]
    sampling = record.get("sampling_s")
    if isinstance(sampling, dict) and sampling.get("median") is not None:
        out.append(f"sampling     median {sampling['median']:.6g} s, min {sampling['min']:.6g} s, "
                   f"max {sampling['max']:.6g} s between rows")
    for key, what in (("skipped_lines", "skipped"), ("dropped_rows", "dropped")):
        entry = record.get(key)
        if isinstance(entry, dict) and entry.get("count"):
            shown = ", ".join(str(x.get("line", x)) if isinstance(x, dict) else str(x)
                              for x in entry.get("lines", [])[:10])
            out.append(f"{what:<12} {entry['count']} ({key.replace('_', ' ')}{': ' + shown if shown else ''})")
    gaps = record.get("time_gaps") or []
    runs = record.get("runs") or []
    if gaps:
        out.append("time gaps    " + ", ".join(f"{g['gap_s']:.6g} s after t_s {g['after_s']:.6g} s" for g in gaps))
    if len(runs) > 1:
        out.append("runs         " + ", ".join(f"{r['run_index']}: {r['t_start_s']:.6g}–{r['t_end_s']:.6g} s "
                                              f"({r['n_rows']} rows)" for r in runs))
    return out
