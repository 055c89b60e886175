"""Export a planner as TorchScript for gapsim's `--planner torchscript:PATH`.

The module follows gapsim's TorchScript planner contract (docs/plantf.md):

    forward(self, data: Dict[str, Tensor]) -> Tensor   # (B, F, 3): x, y, heading

`data` holds the PlanTF input tensors named as the original pipeline names them
(`agent.position`, `map.point_position`, `current_state`, ...), in the ego rear-axle frame;
the result is one pose per 0.1 s in that frame.

The example planner keeps the current speed and follows the mean direction of the nearby
on-route centre lines, with a small seeded MLP of the ego state bending the path, so that
its output depends on the inputs in a non-trivial way. Replace `ExamplePlanner` with your
own module (a trained network, a wrapper around one) and keep the signature.

usage:
    python scripts/export_torchscript_planner.py OUT.pt
    python scripts/export_torchscript_planner.py OUT.pt --input batch.safetensors --output plan.safetensors

With --input, the exported module (reloaded from OUT.pt) is run on the batch stored in
batch.safetensors (tensors named as above) and its plan is written to plan.safetensors
under the key `plan`: gapsim's test compares it with what gapsim computes.
"""

import argparse
import sys
from typing import Dict

import torch
from safetensors.torch import load_file, save_file


class ExamplePlanner(torch.nn.Module):
    """Constant speed along the on-route lane direction, bent by a seeded MLP."""

    def __init__(self, steps: int = 80, dt: float = 0.1):
        super().__init__()
        generator = torch.Generator().manual_seed(0)
        self.steps = steps
        self.dt = dt
        self.fc1 = torch.nn.Linear(4, 16)
        self.fc2 = torch.nn.Linear(16, 1)
        with torch.no_grad():
            for p in self.parameters():
                p.copy_(torch.randn(p.shape, generator=generator) * 0.3)

    def forward(self, data: Dict[str, torch.Tensor]) -> torch.Tensor:
        state = data["current_state"]  # (B, 7): x, y, yaw, v, a, steering, yaw rate
        speed = state[:, 3].clamp(min=0.0)
        # mean orientation of the valid, on-route centre-line points
        orientation = data["map.point_orientation"][:, :, 0]  # (B, M, P)
        valid = data["map.valid_mask"] & data["map.polygon_on_route"].unsqueeze(-1)
        weight = valid.to(orientation.dtype)
        count = weight.sum(dim=(1, 2)).clamp(min=1.0)
        cos = (torch.cos(orientation) * weight).sum(dim=(1, 2)) / count
        sin = (torch.sin(orientation) * weight).sum(dim=(1, 2)) / count
        lane_heading = torch.where(weight.sum(dim=(1, 2)) > 0, torch.atan2(sin, cos), torch.zeros_like(cos))
        # curvature: towards the lane direction over 40 m, bent by the MLP
        bend = 0.01 * torch.tanh(self.fc2(torch.tanh(self.fc1(state[:, 3:7])))).squeeze(-1)
        curvature = lane_heading.clamp(-0.5, 0.5) / 40.0 + bend
        t = torch.arange(1, self.steps + 1, dtype=state.dtype, device=state.device) * self.dt
        s = speed.unsqueeze(-1) * t.unsqueeze(0)  # (B, F) arc length
        k = curvature.unsqueeze(-1)
        heading = k * s
        # exact arc of constant curvature (straight line where k is 0)
        small = k.abs() < 1e-6
        safe_k = torch.where(small, torch.ones_like(k), k)
        x = torch.where(small, s, torch.sin(heading) / safe_k)
        y = torch.where(small, 0.5 * k * s * s, (1.0 - torch.cos(heading)) / safe_k)
        return torch.stack([x, y, heading], dim=-1)


def main(argv) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("out", help="where to write the TorchScript module (.pt)")
    parser.add_argument("--input", help="a batch (safetensors) to run the exported module on")
    parser.add_argument("--output", help="where to write the plan for --input (safetensors, key `plan`)")
    args = parser.parse_args(argv)
    if (args.input is None) != (args.output is None):
        parser.error("--input and --output go together")
    torch.set_num_threads(1)
    module = torch.jit.script(ExamplePlanner().eval())
    module.save(args.out)
    print(f"wrote {args.out}")
    if args.input is not None:
        data = load_file(args.input)
        loaded = torch.jit.load(args.out)
        with torch.no_grad():
            plan = loaded(data)
        save_file({"plan": plan.contiguous()}, args.output)
        print(f"wrote {args.output}: plan {tuple(plan.shape)}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
