"""Loaded by every process of a test's ``accelerate launch`` (this folder is put first on
PYTHONPATH): when ``DEXHAND_DP_PROBE`` names a folder, each rank saves its policy's weights
there as ``rank<i>_model<j>.pt`` at the end of lerobot-train (``Accelerator.end_training``),
so the test can compare the ranks. ``DEXHAND_DP_PROBE_NO_SYNC=1`` hands lerobot its policy
without the DistributedDataParallel wrapper (no gradient all-reduce): the ranks then drift
apart (the test's negative control)."""

import os

if os.environ.get("DEXHAND_DP_PROBE"):
    import accelerate
    import torch

    _end, _prepare_model = accelerate.Accelerator.end_training, accelerate.Accelerator.prepare_model

    def end_training(self):
        folder = os.environ["DEXHAND_DP_PROBE"]
        for i, model in enumerate(self._models):
            state = {k: v.detach().cpu() for k, v in self.unwrap_model(model).state_dict().items()}
            torch.save(state, os.path.join(folder, f"rank{self.process_index}_model{i}.pt"))
        return _end(self)

    def prepare_model(self, model, *args, **kwargs):
        prepared = _prepare_model(self, model, *args, **kwargs)
        if os.environ.get("DEXHAND_DP_PROBE_NO_SYNC") == "1":
            return self.unwrap_model(prepared)
        return prepared

    accelerate.Accelerator.end_training = end_training
    accelerate.Accelerator.prepare_model = prepare_model
