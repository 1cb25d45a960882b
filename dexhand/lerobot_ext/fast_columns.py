"""Action chunks read without decoding images: a fix of lerobot 0.6.1's dataset reader.

Why: to return a sample's chunk of future actions (``delta_timestamps``), lerobot 0.6.1's
``DatasetReader._query_hf_dataset`` indexes ``hf_dataset[key][indices]``; with ``datasets`` 4.x
that fetches whole rows, so a dataset whose images are stored as frames (not video) decodes
every image of the chunk to read 10 floats. Measured on a 50-episode ``grasp_hold`` recording
(96x128 PNG frames): 206 ms per sample, 11 images decoded; with this patch 1 image per sample.
:func:`install` replaces that one method: non-image keys are read from a tensor of the column
cached per loaded table (rebuilt when the reader loads another table); image keys, and anything
else, go through lerobot's own code. The values returned are the same tensors (tested).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

# The lerobot internal this module replaces (checked by tests/test_lerobot_compat.py).
PATCHED = "lerobot.datasets.dataset_reader:DatasetReader._query_hf_dataset"
_CACHE = "_dexhand_columns"


def _column(reader: Any, key: str) -> torch.Tensor:
    """The whole ``key`` column of the reader's loaded table as one tensor, cached (the frame
    cache stands in for the table while it reads a sample: its ``source_table``)."""
    table = getattr(reader.hf_dataset, "source_table", reader.hf_dataset)
    cache = reader.__dict__.get(_CACHE)
    if cache is None or cache[0] is not table:  # a new table (load, resume): new columns
        cache = (table, {})
        reader.__dict__[_CACHE] = cache
    columns = cache[1]
    if key not in columns:
        values = table.select_columns([key]).with_format("numpy")[key]
        columns[key] = torch.from_numpy(np.stack(values))
    return columns[key]


def install() -> None:
    """Replace ``DatasetReader._query_hf_dataset`` (idempotent)."""
    from lerobot.datasets.dataset_reader import DatasetReader

    original = DatasetReader._query_hf_dataset
    if getattr(original, "_dexhand_fast_columns", False):
        return

    def _query_hf_dataset(self: Any, query_indices: dict[str, list[int]]) -> dict:
        images = set(self._meta.image_keys) | set(self._meta.video_keys)
        rest = {k: v for k, v in query_indices.items() if k in images}
        result = original(self, rest) if rest else {}
        for key, indices in query_indices.items():
            if key in images:
                continue
            mapping = self._absolute_to_relative_idx
            rows = indices if mapping is None else [mapping[i] for i in indices]
            result[key] = _column(self, key)[rows]
        return result

    _query_hf_dataset._dexhand_fast_columns = True  # type: ignore[attr-defined]
    _query_hf_dataset._dexhand_original = original  # type: ignore[attr-defined]
    DatasetReader._query_hf_dataset = _query_hf_dataset
