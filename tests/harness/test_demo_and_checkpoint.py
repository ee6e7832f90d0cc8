"""The demo end to end through the CLI, and its checkpoint read by Python's safetensors and torch."""

import json
import struct

import pytest
from PIL import Image
from safetensors import safe_open


@pytest.fixture(scope="module")
def demo(run, tmp_path_factory):
    out_dir = tmp_path_factory.mktemp("demo")
    proc = run("demo", "--model", "tests/data/tiny_model.yaml", "--steps", "30", "--batch", "8", "--out", str(out_dir))
    assert proc.returncode == 0, proc.stderr
    return out_dir, proc


def test_demo_reports_every_instruction_and_plots(demo):
    out_dir, proc = demo
    for instruction in ["open the microwave", "turn on the light switch", "slide the cabinet open", "move the kettle"]:
        assert f'"{instruction}"' in proc.stdout
    assert "RMS to own task" in proc.stdout
    png = out_dir / "demo_chunks.png"
    with Image.open(png) as img:
        assert img.format == "PNG" and img.width >= 1000


def test_checkpoint_is_plain_safetensors_with_metadata(demo):
    out_dir, _ = demo
    path = out_dir / "demo_policy.safetensors"
    with safe_open(str(path), framework="pt") as f:
        meta = f.metadata()
        config = json.loads(meta["model_config"])
        assert meta["format"] == "playfusion-policy" and meta["format_version"] == "1"
        assert meta["language_model"] == "sentence-transformers/all-MiniLM-L6-v2"
        assert json.loads(meta["joint_names"]) == config["joint_names"]
        assert int(meta["horizon"]) == config["horizon"] == 16
        codebook = f.get_tensor("unet.vq.codebook")
        channels = round(config["unet"]["down_dims"][-1] * config["unet"]["quantised_fraction"])
        assert tuple(codebook.shape) == (config["unet"]["vq"]["codebook_size"], channels)
        assert tuple(f.get_tensor("cond.language.vq.codebook").shape) == (32, config["language"]["goal_dim"])
        norm = json.loads(meta["action_normalizer"])
        assert len(norm["scale"]) == config["action_dim"]


def test_inspect_checkpoint_and_refusal_of_a_corrupt_file(run, demo, tmp_path):
    out_dir, _ = demo
    ok = run("inspect-checkpoint", str(out_dir / "demo_policy.safetensors"))
    assert ok.returncode == 0, ok.stderr
    assert "fr3_joint1" in ok.stdout and "T_o 1" in ok.stdout
    data = (out_dir / "demo_policy.safetensors").read_bytes()
    bad = tmp_path / "cut.safetensors"
    bad.write_bytes(data[: len(data) // 3])
    proc = run("inspect-checkpoint", str(bad))
    assert proc.returncode != 0
    assert "cut.safetensors" in proc.stderr and "truncated or corrupt" in proc.stderr
    # A header that claims more bytes than the file holds.
    lying = tmp_path / "lying.safetensors"
    lying.write_bytes(struct.pack("<Q", 10**12) + b"{}")
    proc = run("inspect-checkpoint", str(lying))
    assert proc.returncode != 0 and "lying.safetensors" in proc.stderr


def test_embed_with_checkpoint_reports_code_and_nearest_training_instruction(run, demo):
    out_dir, _ = demo
    proc = run(
        "embed",
        "--json",
        "--checkpoint",
        str(out_dir / "demo_policy.safetensors"),
        "please open the microwave door",
        "turn the light switch on",
    )
    assert proc.returncode == 0, proc.stderr
    first, second = json.loads(proc.stdout)
    assert 0 <= first["language_code"] < 32 and first["code_distance"] >= 0
    assert first["nearest_training_instruction"]["instruction"] == "open the microwave"
    assert second["nearest_training_instruction"]["instruction"] == "turn on the light switch"
    assert 0.5 < first["nearest_training_instruction"]["cosine_similarity"] <= 1.0
