"""The Rust all-MiniLM-L6-v2 (`playfusion embed`) against sentence-transformers on the same model
folder: cosine >= 0.99999 and max |difference| <= 1e-4 for every sentence."""

import json
import os

import numpy as np
import pytest
from sentence_transformers import SentenceTransformer

LONG = " ".join(f"then move block number {i} to the left of the red bowl" for i in range(40))  # > 256 tokens
SENTENCES = [
    "open the microwave",
    "Open the microwave.",
    "OPEN THE MICROWAVE!",
    "please open the microwave door",
    "pull the microwave open",
    "could you open up the microwave?",
    "turn on the light switch",
    "switch the light on",
    "flip the light switch",
    "turn off the lights",
    "slide the cabinet to the right",
    "push the sliding door open",
    "open the hinge cabinet",
    "swing the left cabinet door open",
    "move the kettle to the back burner",
    "put the kettle on the top left burner",
    "turn on the bottom burner",
    "twist the knob for the lower stove",
    "turn on the top burner",
    "pick up the red block",
    "pick up the red block and place it in the blue bowl",
    "stack the green cube on the yellow one",
    "push the blue block into the drawer",
    "close the drawer",
    "rotate the red block 90 degrees",
    "lift the pink block from the slider",
    "put 3 blocks in box 2",
    "move 10 cm forward",
    "go to position 0.5, -0.3, 1.2",
    "grasp object #42 now",
    "open the microwave and then switch on the light",
    "first open the cabinet, then move the kettle",
    "wipe the table with the sponge",
    "hang the mug on the rack",
    "place the plate in the drying rack",
    "put the carrot in the pan",
    "put the bread in the toaster",
    "öffne die Mikrowelle",
    "ouvre le micro-ondes s'il te plaît",
    "abre el microondas",
    "电子レンジを開けて",
    "打开微波炉",
    "открой микроволновку",
    "café crème brûlée naïve façade",
    "emoji 🤖 robot arm 🦾",
    "tabs\tand\nnewlines\r\nin text",
    "  leading and trailing spaces  ",
    "punctuation!!! ??? ... ;;; ---",
    "a",
    "",
    "x" * 300,
    LONG,
    "The quick brown fox jumps over the lazy dog",
    "stop",
]


@pytest.fixture(scope="module")
def reference():
    return SentenceTransformer(os.environ["PLAYFUSION_MINILM_DIR"], device="cpu")


def test_embeddings_match_sentence_transformers(run, reference):
    assert len(SENTENCES) >= 50
    proc = run("embed", "--json", *SENTENCES)
    assert proc.returncode == 0, proc.stderr
    got = json.loads(proc.stdout)
    assert [r["text"] for r in got] == SENTENCES
    ours = np.array([r["embedding"] for r in got], dtype=np.float64)
    ref = reference.encode(SENTENCES, batch_size=8, convert_to_numpy=True).astype(np.float64)
    assert ours.shape == ref.shape == (len(SENTENCES), 384)
    worst_cos, worst_diff = 1.0, 0.0
    for text, a, b in zip(SENTENCES, ours, ref):
        cos = float(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)))
        diff = float(np.abs(a - b).max())
        worst_cos, worst_diff = min(worst_cos, cos), max(worst_diff, diff)
        assert cos >= 0.99999 and diff <= 1e-4, f"{text[:60]!r}: cosine {cos:.7f}, max |diff| {diff:.2e}"
    print(f"worst cosine {worst_cos:.8f}, worst max |diff| {worst_diff:.2e}")
    long_entry = got[SENTENCES.index(LONG)]
    assert long_entry["tokens"] == 256, "the long sentence is truncated at the model's 256-token limit"


def test_missing_model_folder_is_explained(run, tmp_path):
    env_dir = tmp_path / "nowhere"
    proc = run("embed", "--model-dir", str(env_dir), "hello")
    assert proc.returncode != 0
    assert str(env_dir) in proc.stderr and "bootstrap.sh" in proc.stderr
    partial = tmp_path / "partial"
    partial.mkdir()
    (partial / "config.json").write_text("{}")
    proc = run("embed", "--model-dir", str(partial), "hello")
    assert proc.returncode != 0 and "lacks tokenizer.json" in proc.stderr
