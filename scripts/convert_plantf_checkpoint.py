"""Convert a released PlanTF Lightning checkpoint (.ckpt) into a safetensors weights file
that gapsim loads by the original parameter names (`--planner plantf:OUT.safetensors`).

The checkpoint's `state_dict` holds the LightningModule's tensors; the network's keys are
prefixed `model.` (planTF's own loader strips that prefix). Every `model.*` tensor is
kept, BatchNorm running statistics and `num_batches_tracked` included; other keys (the
Lightning module's own, if any) are listed and dropped.

usage:
    python scripts/convert_plantf_checkpoint.py planTF.ckpt OUT.safetensors
"""

import argparse
import json
import sys

import torch
from safetensors.torch import save_file


def convert(ckpt_path: str, out_path: str, trust: bool) -> int:
    try:
        ckpt = torch.load(ckpt_path, map_location="cpu", weights_only=not trust)
    except Exception as e:  # pickle refused: the checkpoint holds more than tensors
        print(
            f"error: {ckpt_path}: cannot load with weights_only=True ({e}).\n"
            "If you trust the file, rerun with --trust (it unpickles arbitrary objects).",
            file=sys.stderr,
        )
        return 1
    state = ckpt.get("state_dict", ckpt) if isinstance(ckpt, dict) else None
    if not isinstance(state, dict):
        print(f"error: {ckpt_path}: no state_dict in the checkpoint", file=sys.stderr)
        return 1
    weights, dropped = {}, []
    for key, value in state.items():
        if not key.startswith("model."):
            dropped.append(key)
            continue
        if not torch.is_tensor(value):
            print(f"error: {ckpt_path}: {key} is a {type(value).__name__}, not a tensor", file=sys.stderr)
            return 1
        weights[key[len("model."):]] = value.detach().cpu().contiguous()
    if not weights:
        print(f"error: {ckpt_path}: no `model.` keys in the state_dict", file=sys.stderr)
        return 1
    meta = {
        "format": "plantf-weights/1",
        "source": ckpt_path,
        "epoch": str(ckpt.get("epoch", "")) if isinstance(ckpt, dict) else "",
    }
    save_file(weights, out_path, metadata={"plantf_weights": json.dumps(meta)})
    n = sum(v.numel() for k, v in weights.items() if not k.endswith("num_batches_tracked"))
    print(f"wrote {out_path}: {len(weights)} tensors, {n:,} values")
    if dropped:
        print(f"dropped {len(dropped)} keys without the `model.` prefix: {', '.join(dropped[:8])}")
    return 0


def main(argv) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("ckpt", help="the Lightning checkpoint (.ckpt)")
    parser.add_argument("out", help="the safetensors file to write")
    parser.add_argument("--trust", action="store_true", help="allow unpickling non-tensor objects")
    args = parser.parse_args(argv)
    return convert(args.ckpt, args.out, args.trust)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
