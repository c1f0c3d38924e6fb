"""Build and start the C reference target (acquisition/remote/c_target/) for tests.

The target is built with the exported target-side control (``dhcvt export --target-c``) of the
given documents, as a rig's target would be; every start listens on 127.0.0.1 with an ephemeral
port and is terminated by :func:`stop_all`.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

C_DIR = Path(__file__).resolve().parents[1] / "acquisition" / "remote" / "c_target"
CC = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
#: The endpoint's own files (protocol, wire format, rows, real-time loop, authentication, stub rig).
ENDPOINT_SOURCES = ("dhcvt_endpoint.c", "dhcvt_wire.c", "dhcvt_blocks.c", "control_target.c", "hal_loopback.c")
EXPORTED_SOURCES = ("dhcvt_target.c", "dhcvt_target_params.c", "dhcvt_comp.c")


def endpoint_sources() -> list[Path]:
    """Every C file of the endpoint that exists on this branch (new ones are picked up by name)."""
    extra = sorted(p.name for p in C_DIR.glob("dhcvt_*.c") if p.name not in ENDPOINT_SOURCES)
    return [C_DIR / n for n in (*ENDPOINT_SOURCES, *extra) if (C_DIR / n).exists()]


def build_target(work: Path, documents: object) -> Path:
    """Export ``documents`` into ``work/control`` and compile the target there; the binary's path."""
    from dhcvt.acquisition.target.cexport import write_target_c

    d = work / "control"
    write_target_c(d, documents)
    out = work / "dhcvt_reference_target"
    cmd = [str(CC), "-std=c99", "-Wall", "-Wextra", "-pedantic", "-O2", "-ffp-contract=off",
           "-DDHCVT_TARGET_CONTROL", "-I", str(d), *(str(p) for p in endpoint_sources()),
           *(str(d / s) for s in EXPORTED_SOURCES), "-o", str(out), "-lm", "-lpthread"]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    if res.returncode != 0:
        raise RuntimeError(f"building the C reference target failed: {res.stderr}")
    return out


class TargetProcesses:
    """Started targets (each: ``start(*args)`` → ``'127.0.0.1:PORT'``); :meth:`stop_all` ends them."""

    def __init__(self, binary: Path) -> None:
        self.binary = binary
        self.procs: list[subprocess.Popen[str]] = []
        self.banner: list[str] = []

    def start(self, *args: str) -> str:
        proc = subprocess.Popen([str(self.binary), "--port", "0", *args], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        self.procs.append(proc)
        assert proc.stdout is not None
        while True:
            line = proc.stdout.readline()
            self.banner.append(line)
            if "listening on" in line or not line:
                break
        if "listening on" not in line:
            raise RuntimeError("the C target did not start: " + "".join(self.banner) + proc.stderr.read())
        return line.split("listening on ")[1].split()[0]

    def stop_all(self) -> None:
        for proc in self.procs:
            if proc.poll() is None:
                proc.terminate()
            try:
                proc.wait(5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(5)
