"""LeRobot 0.4.4's DiffusionPolicy at config/model/lerobot_small.yaml's configuration, timed per chunk.

Runs in its own environment (.cache/lerobot-venv, made by launch_scripts/bench.sh from
launch_scripts/lerobot.lock): lerobot 0.4.4 needs torch < 2.11, which cannot sit beside the
project's torch 2.13. One 96x96 camera, ResNet-18 with GroupNorm (no crop, no pretrained weights), T_o 2,
H 16, U-Net (64, 128, 256), timestep embedding 64, DDIM 10 over 100 training steps. Times
`DiffusionModel.generate_actions` (vision once, then the denoising loop), batch 1, after warm-up.
Prints one JSON object.
"""

import argparse
import json
import statistics
import time

import torch
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig
from lerobot.policies.diffusion.modeling_diffusion import DiffusionModel


def model(steps: int, scheduler: str) -> DiffusionModel:
    config = DiffusionConfig(
        input_features={
            "observation.state": PolicyFeature(type=FeatureType.STATE, shape=(8,)),
            "observation.images.front": PolicyFeature(type=FeatureType.VISUAL, shape=(3, 96, 96)),
        },
        output_features={"action": PolicyFeature(type=FeatureType.ACTION, shape=(8,))},
        down_dims=(64, 128, 256),
        diffusion_step_embed_dim=64,
        crop_shape=None,
        noise_scheduler_type=scheduler,
        num_train_timesteps=100,
        num_inference_steps=steps,
    )
    return DiffusionModel(config).eval()


def chunk_ms(net: DiffusionModel, iters: int) -> float:
    batch = {"observation.state": torch.randn(1, 2, 8), "observation.images": torch.rand(1, 2, 1, 3, 96, 96)}
    times = []
    with torch.inference_mode():
        for i in range(iters + 2):
            start = time.perf_counter()
            net.generate_actions(batch)
            if i >= 2:
                times.append((time.perf_counter() - start) * 1e3)
    return statistics.median(times)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--iters", type=int, default=15)
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    print(
        json.dumps(
            {
                "lerobot": __import__("lerobot").__version__,
                "torch": torch.__version__,
                "threads": a.threads,
                "ddim10_chunk_ms_median": chunk_ms(model(10, "DDIM"), a.iters),
            }
        )
    )


if __name__ == "__main__":
    main()
