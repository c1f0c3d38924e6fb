"""The compiled control step, loaded in process: build on first use, cache, call through ctypes.

The per-period control has one readable definition (:mod:`acquisition.target.reference`) and one
compiled artefact: the portable C99 of ``c/`` (``dhcvt_target.c`` the step, ``dhcvt_layout.c`` the
layout check) and of ``hysteresis/c/dhcvt_compensator.c`` (every hysteresis family and its inverse,
the hysteresis package's one C form), configured at run
time from a packed layout (:mod:`acquisition.target.layout`). The simulator runs that C step in
process (:class:`acquisition.target.sim_target.SimTarget`), the C target on its hardware.

Build, the way scientific Python packages build C on first use (:mod:`dhcvt.datasets.cbuild`): the
system compiler (``$CC``, else ``cc``) compiles the sources with ``-std=c99 -O2 -ffp-contract=off
-fPIC -shared`` (no fast-math: the step rounds as the Python reference does) into a shared library
in a cache directory (``$DHCVT_CACHE_DIR``, else ``$XDG_CACHE_HOME/dhcvt`` or ``~/.cache/dhcvt``),
named by the sha256 of the sources, the generated layout header and the flags; later runs load it
without compiling.
Without a compiler :func:`library` raises :class:`CompilerNotFoundError`, whose message says what
to install; the simulator then runs the Python reference step (correct, slower).
"""

from __future__ import annotations

import ctypes
from functools import lru_cache
from importlib import resources
from pathlib import Path

import numpy as np

from dhcvt.acquisition.target import layout as L
from dhcvt.acquisition.target.blocks import SAMPLE_DTYPE, SETPOINT_DTYPE, BlockError
from dhcvt.datasets import cbuild
from dhcvt.datasets.cbuild import CompilerNotFoundError, cache_dir, find_compiler

#: The C sources of the step (``c/``; the compensator's from the hysteresis package's ``c/``),
#: compiled into one shared library.
SOURCES = ("dhcvt_target.c", "dhcvt_compensator.c", "dhcvt_layout.c")
HEADERS = ("dhcvt_target.h", "dhcvt_compensator.h", "dhcvt_layout.h")
_HYSTERESIS_FILES = ("dhcvt_compensator.c", "dhcvt_compensator.h")
CFLAGS = ("-std=c99", "-O2", "-ffp-contract=off", "-fPIC", "-shared")
_REASON_BYTES = 512


class LayoutError(BlockError):
    """A layout the C validator refused (the message is its one-line reason)."""


def source_files() -> dict[str, str]:
    """Every file the build needs: the shipped sources and the generated layout header."""
    folder = resources.files("dhcvt.acquisition.target") / "c"
    comp_folder = resources.files("dhcvt.hysteresis") / "c"
    files = {name: ((comp_folder if name in _HYSTERESIS_FILES else folder) / name).read_text(encoding="utf-8")
             for name in SOURCES + HEADERS}
    files["dhcvt_target_layout.h"] = L.layout_header()
    return files


def build(directory: Path | None = None) -> Path:
    """The shared library's path, compiling it if the cache has no build of these sources."""
    return cbuild.build("dhcvt_control", source_files(), SOURCES, CFLAGS, compiler=find_compiler(),
                        purpose="to run the compiled control step", directory=directory)


_i64, _p = ctypes.c_int64, ctypes.c_void_p


@lru_cache(maxsize=1)
def library() -> ctypes.CDLL:
    """The loaded shared library (built on first use; :class:`CompilerNotFoundError` without a compiler)."""
    lib = ctypes.CDLL(str(build()))
    for name in ("dhcvt_sizeof_state", "dhcvt_sizeof_config", "dhcvt_sizeof_setpoint", "dhcvt_sizeof_sample"):
        getattr(lib, name).restype = _i64
        getattr(lib, name).argtypes = []
    lib.dhcvt_layout_check.restype = ctypes.c_int
    lib.dhcvt_layout_check.argtypes = [_p, ctypes.c_size_t, ctypes.c_char_p, ctypes.c_size_t]
    lib.dhcvt_layout_load.restype = ctypes.c_int
    lib.dhcvt_layout_load.argtypes = [_p, ctypes.c_size_t, _p, ctypes.c_char_p, ctypes.c_size_t]
    lib.dhcvt_target_init.restype = None
    lib.dhcvt_target_init.argtypes = [_p]
    lib.dhcvt_target_enter_safe_state.restype = None
    lib.dhcvt_target_enter_safe_state.argtypes = [_p, _i64]
    lib.dhcvt_run_recorded.restype = _i64
    lib.dhcvt_run_recorded.argtypes = [_p, _p, _p, _p, _i64, _p]
    lib.dhcvt_sim_period.restype = ctypes.c_int32
    lib.dhcvt_sim_period.argtypes = [_p, _p, _p, _p, _p]
    if lib.dhcvt_sizeof_setpoint() != SETPOINT_DTYPE.itemsize or lib.dhcvt_sizeof_sample() != SAMPLE_DTYPE.itemsize:
        raise RuntimeError("the C control step's row structs differ from SETPOINT_DTYPE/SAMPLE_DTYPE in size")
    return lib


def available() -> bool:
    """Whether the compiled step can be loaded here (a compiler, or a cached build)."""
    try:
        library()
    except CompilerNotFoundError:
        return False
    return True


def _aligned(n_bytes: int) -> np.ndarray:
    return np.zeros(max(1, (int(n_bytes) + 7) // 8), dtype=np.float64)


def check_layout(layout: bytes) -> str | None:
    """The C validator's one-line reason for refusing ``layout`` (None: it can run)."""
    lib = library()
    buf = _aligned(len(layout))
    buf.view(np.uint8)[: len(layout)] = np.frombuffer(layout, dtype=np.uint8)
    reason = ctypes.create_string_buffer(_REASON_BYTES)
    rc = lib.dhcvt_layout_check(buf.ctypes.data, len(layout), reason, _REASON_BYTES)
    return None if rc == 0 else reason.value.decode("utf-8", "replace")


class CStep:
    """The compiled step configured from one layout, with its state (one :class:`ReferenceControl`'s worth).

    Parameters
    ----------
    layout : bytes
        :func:`acquisition.target.layout.pack_documents`. Refused with :class:`LayoutError` (the
        C validator's reason) when it cannot run.
    """

    def __init__(self, layout: bytes) -> None:
        lib = self._lib = library()
        self.layout = bytes(layout)
        self.layout_sha256 = L.layout_hash(self.layout)
        self._layout = _aligned(len(self.layout))
        self._layout.view(np.uint8)[: len(self.layout)] = np.frombuffer(self.layout, dtype=np.uint8)
        self._config = _aligned(lib.dhcvt_sizeof_config())
        reason = ctypes.create_string_buffer(_REASON_BYTES)
        if lib.dhcvt_layout_load(self._layout.ctypes.data, len(self.layout), self._config.ctypes.data, reason,
                                 _REASON_BYTES) != 0:
            raise LayoutError(reason.value.decode("utf-8", "replace"))
        self._state = _aligned(lib.dhcvt_sizeof_state())
        #: Views of the state's integer and float arrays (offsets: acquisition.target.layout CI_*, CF_*).
        self.ci = self._state.view(np.int64)[: L.N_CI]
        self.cf = self._state[L.N_CI: L.N_CI + L.N_CF]
        self.reset()

    @property
    def state_address(self) -> int:
        return int(self._state.ctypes.data)

    @property
    def config_address(self) -> int:
        return int(self._config.ctypes.data)

    def reset(self) -> None:
        """Back to before period 0."""
        self._lib.dhcvt_target_init(self._state.ctypes.data)

    def enter_safe_state(self, fault_code: int) -> None:
        self._lib.dhcvt_target_enter_safe_state(self._state.ctypes.data, int(fault_code))

    def run_recorded(self, setpoints: np.ndarray, counts: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """The step over recorded set-points and raw counters (n, 3): a sample block (truth NaN).

        ``out``: a sample block of n rows to write into (its truth channels left as they are).
        """
        sp = np.ascontiguousarray(setpoints, dtype=SETPOINT_DTYPE)
        c = np.ascontiguousarray(counts, dtype=np.int64)
        if c.shape != (sp.shape[0], 3):
            raise BlockError(f"run_recorded: counts must have shape ({sp.shape[0]}, 3), got {c.shape}")
        if out is None:
            out = np.zeros(sp.shape[0], dtype=SAMPLE_DTYPE)
            for name in SAMPLE_DTYPE.names or ():
                if name.startswith("truth_"):
                    out[name] = np.nan
        elif out.dtype != SAMPLE_DTYPE or out.shape != (sp.shape[0],) or not out.flags.c_contiguous:
            raise BlockError(f"run_recorded: out must be a C-contiguous SAMPLE_DTYPE block of {sp.shape[0]} rows")
        self._lib.dhcvt_run_recorded(self._state.ctypes.data, self._config.ctypes.data, sp.ctypes.data,
                                     c.ctypes.data, sp.shape[0], out.ctypes.data)
        return out

    @property
    def sim_period_address(self) -> int:
        """Address of :c:func:`dhcvt_sim_period` (one period of software in the loop, ``c/dhcvt_target.h``),
        which the simulator's compiled loop calls (:func:`acquisition.sim.physics.run_sil_block`)."""
        return int(ctypes.cast(self._lib.dhcvt_sim_period, ctypes.c_void_p).value or 0)


__all__ = ["CFLAGS", "CStep", "CompilerNotFoundError", "LayoutError", "SOURCES", "available", "build", "cache_dir",
           "check_layout", "find_compiler", "library", "source_files"]
