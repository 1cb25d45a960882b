"""Action chunks of an image dataset are read without decoding images, with the same values."""

from __future__ import annotations

import pytest
import torch
from pipeline_fixtures import require_lerobot_datasets

require_lerobot_datasets()

import datasets.features  # noqa: E402
from lerobot.datasets.dataset_reader import DatasetReader  # noqa: E402
from lerobot.datasets.lerobot_dataset import LeRobotDataset  # noqa: E402
from toy_dataset import make_toy_vision_dataset  # noqa: E402

from dexhand.lerobot_ext import fast_columns  # noqa: E402

CHUNK = {"action": [i / 30 for i in range(10)]}  # dexbc's 10 future actions at 30 fps


@pytest.fixture(scope="module")
def image_dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("fc") / "toy_images"
    make_toy_vision_dataset(root, episodes_per_target=1, n_frames=15)  # 2 episodes x 15 frames
    return root


def _samples(root, episodes=None) -> list[dict]:
    ds = LeRobotDataset("local/toy_images", root=root, episodes=episodes, delta_timestamps=CHUNK)
    return [ds[i] for i in range(len(ds))]


def _count_image_decodes(monkeypatch) -> list[int]:
    calls = [0]
    decode = datasets.features.Image.decode_example

    def counting(self, *args, **kwargs):
        calls[0] += 1
        return decode(self, *args, **kwargs)

    monkeypatch.setattr(datasets.features.Image, "decode_example", counting)
    return calls


@pytest.mark.parametrize("episodes", [None, [1]], ids=["all", "episode-1-only"])
def test_samples_are_identical_and_decode_one_image_each(image_dataset, monkeypatch, episodes):
    fast_columns.install()
    patched = DatasetReader._query_hf_dataset
    assert patched._dexhand_fast_columns
    calls = _count_image_decodes(monkeypatch)
    with monkeypatch.context() as m:  # lerobot's own reader
        m.setattr(DatasetReader, "_query_hf_dataset", patched._dexhand_original)
        reference = _samples(image_dataset, episodes)
    decodes_lerobot, calls[0] = calls[0], 0
    ours = _samples(image_dataset, episodes)
    assert len(ours) == len(reference) == (30 if episodes is None else 15)
    for ref, got in zip(reference, ours, strict=True):
        assert ref.keys() == got.keys()
        for key, value in ref.items():
            if isinstance(value, torch.Tensor):
                assert value.dtype == got[key].dtype and torch.equal(value, got[key]), key
            else:
                assert value == got[key], key
    # the chunk's padding at an episode's end comes out the same (last action repeated)
    assert any(bool(s["action_is_pad"].any()) for s in ours)
    assert calls[0] == len(ours)  # one image per sample: its own frame
    assert decodes_lerobot >= 8 * len(reference)  # lerobot decoded the chunk's images too


def test_the_patched_name_exists_in_the_pinned_lerobot():
    module, name = fast_columns.PATCHED.split(":")
    cls, method = name.split(".")
    assert module == DatasetReader.__module__ and cls == DatasetReader.__name__
    assert callable(getattr(DatasetReader, method))
