"""Crash-safe streaming writer of dhcvt datasets (format: :mod:`ident.dataset`, ``datasets/FORMAT.md``).

Guarantees
----------
* ``meta.json`` is written atomically (temporary file, fsync, ``os.replace``) when the writer
  opens, with status ``running``, and again when it closes, with status ``complete`` or
  ``aborted``, the reason, the row count and the SHA-256 of ``data.csv``.
* ``data.csv`` is opened in append mode; rows are buffered (as values; they are formatted a
  block at a time, one ``%`` operation per block) and handed to the operating system
  (``write`` + ``flush``) whenever ``flush_interval_s`` of *run time* (the ``t_s`` column) has
  passed since the last flush, and at close. A process killed at any point (SIGKILL included)
  leaves every row up to the last flush readable; at most a partial last line is lost, which
  :func:`ident.dataset.recover_dataset` (``dhcvt datasets recover``) cuts off.
* No ``os.fsync`` per flush: a killed *process* loses nothing the OS already has; only a power
  cut can lose the OS cache (the final close does fsync).

Examples
--------
>>> import tempfile, pathlib
>>> from dhcvt.datasets.dataset import read_dataset
>>> out = pathlib.Path(tempfile.mkdtemp()) / "run"
>>> cols = ("t_s", "flywheel_counts", "load_counts", "motor_counts", "ratio_desired")
>>> enc = {"flywheel": (2000, 32), "load": (2000, 32), "motor": (2000, 32)}
>>> with DatasetWriter(out, cols, experiment="demo", parameters={}, encoders=enc) as w:
...     w.append((0.0, 0, 0, 0, 0.0))
...     w.append((0.001, 1, 0, 2, 0.5))
>>> read_dataset(out).data.shape
(2, 5)
"""

from __future__ import annotations

import hashlib
import os
import signal
import threading
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from itertools import chain
from pathlib import Path
from types import TracebackType
from typing import Any

from dhcvt.datasets.dataset import (
    DATA_FILE,
    META_FILE,
    STATUS_ABORTED,
    STATUS_COMPLETE,
    STATUS_RUNNING,
    header_line,
    new_meta,
    row_template,
    utc_now_iso,
    validate_columns,
    write_json_atomic,
)

#: Default flush interval in s of run time (the task requires at most 0.5 s).
FLUSH_INTERVAL_DEFAULT_S = 0.25

#: Signals whose (Python-level) handlers may interrupt a run: Ctrl-C and the run loop's SIGTERM.
_DEFERRED_SIGNALS: frozenset[int] = frozenset({signal.SIGINT, signal.SIGTERM})


@contextmanager
def _signals_deferred() -> Iterator[None]:
    """Hold SIGINT/SIGTERM back (nothing is lost) for a few lines of code.

    Python runs signal handlers between bytecodes of the main thread, so a ``KeyboardInterrupt``
    can land between two statements that must happen together. Masking the signals in this
    thread (``pthread_sigmask``) is not enough: the OS hands a signal sent to the process to
    any thread that does not mask it (numpy's worker threads, for one), and Python then runs
    the handler in the main thread all the same. So for the block the Python-level handlers
    are replaced by one that only notes the signal; at the end the previous handlers are put
    back and each noted signal is handed to its handler, in order. Other threads never run
    Python signal handlers; there this is a no-op.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    noted: list[int] = []
    previous: dict[int, Any] = {}
    for signum in _DEFERRED_SIGNALS:
        handler = signal.getsignal(signum)
        if handler is None:  # installed outside Python: leave it alone
            continue
        previous[signum] = handler
        signal.signal(signum, lambda s, _frame: noted.append(s))
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        for signum in noted:
            handler = previous[signum]
            if callable(handler):
                handler(signum, None)
            elif handler == signal.SIG_DFL:
                signal.raise_signal(signum)


class DatasetWriter:
    """Append rows to a new dataset directory, crash-safely.

    Parameters
    ----------
    out_dir : path-like
        New dataset directory (created with its parents; must not already hold a dataset).
    columns : sequence of str
        Column names, validated against the format (``t_s`` first, raw counters, units).
    experiment : str
        Experiment (plan) name.
    parameters : mapping
        The experiment's parameters (JSON-serialisable).
    encoders : mapping
        Encoder specs by name (``EncoderSpec`` or ``(counts_per_rev, counter_bits)``).
    flush_interval_s : float
        Hand buffered rows to the OS at least every this many s of run time; in (0, 0.5].
    **meta_options
        Further metadata for :func:`ident.dataset.new_meta`: ``backend``, ``rig_description``,
        ``rig_parameters``, ``seed``, ``control_period_s``, ``software``, ``extra``.
    """

    def __init__(
        self,
        out_dir: str | os.PathLike[str],
        columns: Sequence[str],
        *,
        experiment: str,
        parameters: Mapping[str, Any],
        encoders: Mapping[str, Any],
        flush_interval_s: float = FLUSH_INTERVAL_DEFAULT_S,
        **meta_options: Any,
    ) -> None:
        self.out_dir = Path(out_dir)
        self.columns = tuple(columns)
        self.experiment = experiment
        self.parameters = dict(parameters)
        self.encoders = encoders
        self.flush_interval_s = flush_interval_s
        self.meta_options = dict(meta_options)
        self.meta: dict[str, Any] | None = None
        self.n_rows = 0
        self._fh: Any = None
        self._rows: list[tuple[Any, ...]] = []  # rows since the last flush, formatted at flush
        self._n_columns = len(self.columns)
        self._hash = hashlib.sha256()
        self._last_flush_t_s: float | None = None
        self._closed = False
        self._template = row_template(self.columns)
        self._block_template = ""
        self._block_template_n = 0
        self._count_columns = tuple(i for i, c in enumerate(self.columns) if c.endswith("_counts"))

    # -- lifecycle ---------------------------------------------------------------------------

    def open(self) -> DatasetWriter:
        """Create the directory, write ``meta.json`` (status ``running``) and the CSV header."""
        if self._fh is not None or self._closed:
            raise RuntimeError(f"DatasetWriter({self.out_dir}): open() called twice")
        if not (0.0 < float(self.flush_interval_s) <= 0.5):
            raise ValueError(
                f"DatasetWriter: flush_interval_s must be in (0, 0.5] s of run time, got {self.flush_interval_s!r}"
            )
        validate_columns(self.columns, where=str(self.out_dir / DATA_FILE))
        if self.out_dir.exists() and not self.out_dir.is_dir():
            raise FileExistsError(f"{self.out_dir}: exists and is not a directory; expected a new dataset directory")
        if (self.out_dir / META_FILE).exists() or (self.out_dir / DATA_FILE).exists():
            raise FileExistsError(f"{self.out_dir}: already holds a dataset; choose a new output directory")
        self.out_dir.mkdir(parents=True, exist_ok=True)
        options = dict(self.meta_options)
        options.setdefault("backend", "unknown")
        self.meta = new_meta(
            columns=self.columns, experiment=self.experiment, parameters=self.parameters,
            encoders=self.encoders, **options,
        )
        # A Ctrl-C/SIGTERM (or any error) while opening closes the dataset that already exists on
        # disk as 'aborted' rather than leaving it 'running'. Creating the two files is one step
        # for a signal.
        try:
            with _signals_deferred():
                # Metadata first: a directory with data.csv always has a meta.json saying 'running'.
                write_json_atomic(self.out_dir / META_FILE, self.meta)
                self._fh = open(self.out_dir / DATA_FILE, "ab", buffering=0)
                self._write_bytes(header_line(self.columns).encode("utf-8"))
        except BaseException as exc:
            if self._fh is not None:
                with _signals_deferred():
                    if isinstance(exc, KeyboardInterrupt):
                        reason = f"interrupted: {str(exc) or 'Ctrl-C (KeyboardInterrupt)'} (while opening the dataset)"
                    else:
                        reason = f"error while opening the dataset: {type(exc).__name__}: {exc}"
                    self.close(STATUS_ABORTED, reason)
            raise
        return self

    def __enter__(self) -> DatasetWriter:
        return self.open()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if self._closed:
            return
        if exc_type is None:
            self.close(STATUS_COMPLETE)
        else:
            self.close(STATUS_ABORTED, f"{exc_type.__name__}: {exc}")

    # -- rows --------------------------------------------------------------------------------

    def append(self, row: Sequence[Any]) -> None:
        """Add one row (values in column order; ``row[0]`` is ``t_s``).

        The row is kept as given (a tuple) and formatted with the rest of its block at the
        next flush (one ``%`` operation per block, :func:`dhcvt.datasets.dataset.row_template`), so a
        value that cannot be formatted is reported by that flush (see :meth:`flush`).
        """
        if self._fh is None:
            raise RuntimeError(f"DatasetWriter({self.out_dir}): append() before open() or after close()")
        if len(row) != self._n_columns:
            raise ValueError(
                f"DatasetWriter({self.out_dir}): row has {len(row)} values; expected {len(self.columns)} "
                f"for columns {list(self.columns)}"
            )
        self._rows.append(row if type(row) is tuple else tuple(row))
        self.n_rows += 1
        t_s = float(row[0])
        if self._last_flush_t_s is None:
            self._last_flush_t_s = t_s
        elif t_s - self._last_flush_t_s >= self.flush_interval_s:
            self.flush()
            self._last_flush_t_s = t_s

    def append_block(self, values: Any) -> None:
        """Add a block of rows at once: ``values`` is (n_rows, n_columns), column order, ``t_s`` first.

        The rows are buffered like :meth:`append`'s (counts as ints) and formatted with the
        rest of their flush block by the ``%`` row template.
        """
        if self._fh is None:
            raise RuntimeError(f"DatasetWriter({self.out_dir}): append_block() before open() or after close()")
        import numpy as np

        values = np.ascontiguousarray(values, dtype=np.float64)
        if values.ndim != 2 or values.shape[1] != self._n_columns:
            raise ValueError(
                f"DatasetWriter({self.out_dir}): block has shape {values.shape}; expected (n_rows, "
                f"{self._n_columns}) for columns {list(self.columns)}"
            )
        n = values.shape[0]
        if n == 0:
            return
        rows = values.tolist()
        counts = self._count_columns
        if counts:
            for row in rows:
                for i in counts:
                    row[i] = int(row[i])
        self._rows.extend(map(tuple, rows))
        self.n_rows += n
        t_s = rows[-1][0]
        if self._last_flush_t_s is None:
            self._last_flush_t_s = rows[0][0]
        if t_s - self._last_flush_t_s >= self.flush_interval_s:
            self.flush()
            self._last_flush_t_s = t_s

    def _format_block(self, rows: Sequence[tuple[Any, ...]]) -> str:
        """The CSV text of ``rows``: the row template repeated, applied once to all values."""
        n = len(rows)
        if self._block_template_n != n:
            self._block_template = self._template * n
            self._block_template_n = n
        return self._block_template % tuple(chain.from_iterable(rows))

    def flush(self) -> None:
        """Format the buffered rows and hand them to the OS (one ``write`` of whole lines).

        Raises
        ------
        ValueError
            A buffered row holds a value the format cannot write (not a number, or a
            non-integer count). The rows before it are written; it and the rows after it are
            dropped (and not counted in ``n_rows``), so the file stays a valid dataset.
        """
        if self._fh is None or not self._rows:
            return
        # Format first, then drop the rows from the buffer and write: an interrupt
        # (KeyboardInterrupt from SIGINT/SIGTERM) while formatting leaves every row buffered
        # for close(); only the write itself can be cut short, as with any write.
        rows = self._rows
        try:
            chunk = self._format_block(rows).encode("utf-8")
        except (TypeError, ValueError, OverflowError):
            text, bad, error = self._format_until_bad(rows)
            self._rows = []
            self.n_rows -= len(rows) - bad
            if text:
                self._write_bytes(text.encode("utf-8"))
            first_row = self.n_rows + 1  # 1-based data row of the culprit
            raise ValueError(
                f"DatasetWriter({self.out_dir}): data row {first_row} {rows[bad]!r} cannot be written with "
                f"the row format for columns {list(self.columns)} ({error}); expected numbers (ints for "
                f"*_counts); it and the {len(rows) - bad - 1} rows after it were dropped"
            ) from None
        # Dropping the rows from the buffer and writing them is one step for a signal: an
        # interrupt between the two would lose a whole block that meta.json still counts.
        with _signals_deferred():
            self._rows = []
            self._write_bytes(chunk)

    def _format_until_bad(self, rows: Sequence[tuple[Any, ...]]) -> tuple[str, int, str]:
        """Text of the rows before the first unformattable one, its index and the error text."""
        parts = []
        template = self._template
        for i, row in enumerate(rows):
            try:
                parts.append(template % row)
            except (TypeError, ValueError, OverflowError) as exc:
                return "".join(parts), i, f"{type(exc).__name__}: {exc}"
        return "".join(parts), len(rows), ""  # pragma: no cover - only called after a failure

    def _write_bytes(self, chunk: bytes) -> None:
        view = memoryview(chunk)
        while view:
            written = self._fh.write(view)
            view = view[written:]
        self._hash.update(chunk)

    def close(self, status: str = STATUS_COMPLETE, reason: str | None = None) -> dict[str, Any]:
        """Flush, fsync and close ``data.csv``; write the final ``meta.json`` atomically.

        Parameters
        ----------
        status : {'complete', 'aborted'}
        reason : str, optional
            Why the run ended (required in spirit for ``'aborted'``).

        Returns
        -------
        dict
            The final metadata.

        Raises
        ------
        ValueError
            A buffered row could not be formatted (see :meth:`flush`); the dataset is still
            closed, with status ``'aborted'`` and the error in its reason.
        """
        if status not in (STATUS_COMPLETE, STATUS_ABORTED):
            raise ValueError(f"DatasetWriter.close: status {status!r}; expected 'complete' or 'aborted'")
        if self._closed and self.meta is not None:
            return self.meta
        if self._fh is None:
            raise RuntimeError(f"DatasetWriter({self.out_dir}): close() before open()")
        flush_error: ValueError | None = None
        try:
            try:
                self.flush()
            except ValueError as exc:  # an unformattable row: recorded, dataset closed aborted
                flush_error = exc
            try:
                os.fsync(self._fh.fileno())
            except OSError:
                pass
        finally:
            self._fh.close()
            self._fh = None
            self._closed = True
        if flush_error is not None:
            status = STATUS_ABORTED
            reason = f"{reason}; {flush_error}" if reason else str(flush_error)
        meta = self.meta if self.meta is not None else {}
        meta.update(
            status=status,
            reason=reason,
            end_time_utc=utc_now_iso(),
            n_rows=self.n_rows,
            data_sha256=self._hash.hexdigest(),
        )
        write_json_atomic(self.out_dir / META_FILE, meta)
        if flush_error is not None:
            raise flush_error
        return meta

    @property
    def status(self) -> str:
        """``'running'`` until closed, then the final status."""
        if self.meta is None:
            return STATUS_RUNNING
        return str(self.meta["status"])


__all__ = ["DatasetWriter", "FLUSH_INTERVAL_DEFAULT_S"]
