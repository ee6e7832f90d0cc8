"""Instruction grounding (`instruction_grounding` in the node config): with
`nearest_training_instruction` the node conditions the policy on the nearest training instruction's
embedding, so a paraphrase that the language MLP sends to another task's code gets the code of the
phrase it paraphrases. Checked on the bundled kitchen policy, served over DDS with the simulator as the
robot, for "flick the switch on": `playfusion embed --checkpoint` gives the code of the phrase itself and
the grounded code, and the node's ActionChunks must carry the one its grounding mode names."""

import json
import os
import subprocess
import sys

import node_process
import pytest
import yaml
from test_bundled_policy import HARNESS, POLICY

PHRASE = "flick the switch on"


def codes(run):
    p = run("--threads", "1", "embed", "--json", "--checkpoint", str(POLICY), PHRASE)
    assert p.returncode == 0, p.stderr
    r = json.loads(p.stdout)[0]
    return r["language_code"], r["grounded_language_code"], r["grounded_instruction"]["instruction"]


def served_code(tmp_path, grounding):
    """The language code in the node's chunks for PHRASE, one short closed-loop episode."""
    instructions = tmp_path / "instructions.yaml"
    instructions.write_text(yaml.safe_dump({"single": [{"task": "light switch", "instruction": PHRASE}]}))
    out = tmp_path / grounding
    env = dict(os.environ, ROS_DOMAIN_ID=str(node_process.fresh_domain()))
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "kitchen",
            "eval",
            "--checkpoint",
            str(POLICY),
            "--instructions",
            str(instructions),
            "--episodes",
            "1",
            "--timeout-s",
            "5",
            "--image-size",
            "32",
            "--instruction-grounding",
            grounding,
            "--out",
            str(out),
        ],
        cwd=HARNESS,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    episode = json.loads((out / "results.json").read_text())["episodes"][0]
    assert episode["chunks"] > 0, episode
    return episode["language_code"]


def test_embed_reports_the_grounded_instruction_and_its_code(run):
    own, grounded, instruction = codes(run)
    assert instruction == "turn the light switch on", instruction
    if own == grounded:
        pytest.fail(f"{PHRASE!r} gets code {own} both ways: the bundled policy no longer shows the mis-grounding this test is about")


def test_the_node_conditions_on_the_nearest_training_instruction_when_told_to(run, tmp_path):
    own, grounded, _ = codes(run)
    assert served_code(tmp_path, "nearest_training_instruction") == grounded
    assert served_code(tmp_path, "embedding") == own
