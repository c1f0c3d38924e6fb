"""The dataset format in one home: reading, crash-safe writing, recovery and import of foreign logs.

A dataset is one directory holding ``meta.json`` and ``data.csv`` (``FORMAT.md`` beside this file
gives every key and column). Main names::

    ds = read_dataset(path)                    # Dataset: .data (pandas), .meta (dict)
    with DatasetWriter(path, columns, meta) as w: w.append(row)
    recover_dataset(path)                      # a run that died: status 'aborted', data intact
    import_log(log_csv, load_log_map(map_toml), out_dir)   # e.g. a 20-sim 4C CSV export
"""

from dhcvt.datasets.dataset import Dataset, read_dataset, read_meta, recover_dataset, write_dataset
from dhcvt.datasets.errors import DatasetError
from dhcvt.datasets.log_import import import_log, load_log_map
from dhcvt.datasets.writer import DatasetWriter

__all__ = [
    "Dataset",
    "DatasetError",
    "DatasetWriter",
    "import_log",
    "load_log_map",
    "read_dataset",
    "read_meta",
    "recover_dataset",
    "write_dataset",
]
