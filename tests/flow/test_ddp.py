"""DDP through torchrun on CPU (gloo): two ranks train one epoch and write one checkpoint.

In the default suite (~8 s on 2 cores): the multi-node recipe of docs/distributed.md is
this command with ``--nnodes``/``--rdzv-endpoint`` instead of ``--standalone``.
"""

from __future__ import annotations

import subprocess
import sys

from flowmot.flow.checkpoint import load_checkpoint


def test_torchrun_two_ranks(tiny_root, tmp_path):
    out = tmp_path / "ddp.pt"
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2",
           "-m", "flowmot", "train-flow", "--data", str(tiny_root), "--out", str(out),
           "--epochs", "1", "--model", "tiny", "--n-points", "256", "--batch-size", "1",
           "--val-pairs", "1", "--threads", "1"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    ck = load_checkpoint(out)
    assert ck["epoch"] == 1 and len(ck["history"][0]["batch_losses"]) == 2  # 4 pairs / 2 ranks
