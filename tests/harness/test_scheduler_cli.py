"""`playfusion inspect-scheduler --json` against Python diffusers, computed live in this run."""

import json

import pytest
import torch
from diffusers import DDIMScheduler, DDPMScheduler


@pytest.mark.parametrize("schedule", ["squaredcos_cap_v2", "linear"])
@pytest.mark.parametrize("n,k", [(50, 10), (100, 16), (25, 5)])
def test_schedule_and_timesteps_match_diffusers(run, schedule, n, k):
    out = run(
        "inspect-scheduler", "--schedule", schedule, "--train-steps", str(n), "--sampler", "ddim", "--inference-steps", str(k), "--json"
    )
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout)
    ref = DDPMScheduler(num_train_timesteps=n, beta_schedule=schedule)
    assert torch.allclose(torch.tensor(got["betas"]), ref.betas, atol=1e-6, rtol=0)
    assert torch.allclose(torch.tensor(got["alphas_cumprod"]), ref.alphas_cumprod, atol=1e-6, rtol=0)
    ddim = DDIMScheduler(num_train_timesteps=n, beta_schedule=schedule, set_alpha_to_one=True, steps_offset=0)
    ddim.set_timesteps(k)
    assert got["timesteps"] == [int(t) for t in ddim.timesteps]


def test_invalid_arguments_are_explained(run):
    out = run("inspect-scheduler", "--train-steps", "10", "--sampler", "ddim", "--inference-steps", "20")
    assert out.returncode != 0
    assert "diffusion.inference_steps" in out.stderr and "1..=diffusion.train_steps" in out.stderr


def test_the_schedule_takes_the_diffusers_spelling_and_the_kebab_one(run):
    outs = [
        run("inspect-scheduler", "--schedule", s, "--train-steps", "20", "--inference-steps", "5", "--json")
        for s in ("squaredcos_cap_v2", "squaredcos-cap-v2")
    ]
    assert all(o.returncode == 0 for o in outs), [o.stderr for o in outs]
    assert outs[0].stdout == outs[1].stdout
