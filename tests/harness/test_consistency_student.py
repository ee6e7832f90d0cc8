"""The bundled consistency student (config/policies/kitchen_consistency.safetensors, `playfusion distill`)
served by the node through the whole command path, the kitchen sim as the robot: it says what it is, does
its card's guard task from held-out instructions, plans chunks that continue the executing one (real-time
chunking's inpainting), stops on a stop word, and keeps the limits the sim audits at the robot's side."""

import json
import pathlib
import time

import kitchen_action
import node_process
import pytest

HARNESS = pathlib.Path(__file__).resolve().parent
ROOT = HARNESS.parents[1]
STUDENT = ROOT / "config" / "policies" / "kitchen_consistency.safetensors"
CARD = ROOT / "config" / "policies" / "kitchen_consistency.json"
TEACHER_CARD = ROOT / "config" / "policies" / "kitchen.json"


def test_the_student_says_what_it_is(run):
    p = run("inspect-checkpoint", str(STUDENT))
    assert p.returncode == 0, p.stderr
    assert "consistency student" in p.stdout and "2 steps" in p.stdout, p.stdout
    card = json.loads(CARD.read_text())
    assert {"teacher", "distillation", "evaluation", "distill_command", "guard_task"} <= set(card), card.keys()


def test_the_student_does_the_guard_task_in_closed_loop_within_the_limits(tmp_path):
    card, teacher = json.loads(CARD.read_text()), json.loads(TEACHER_CARD.read_text())
    task = card["guard_task"]  # the student's most reliable task in its own evaluation
    r = node_process.guard_eval(
        STUDENT, ROOT / teacher["data"]["eval_instructions"], task, tmp_path / "eval", teacher.get("guard_timeout_s", 30)
    )
    if r["summary"]["successes"] < 2:
        pytest.fail(f"the student completed '{task}' in {r['summary']['successes']}/3 episodes: {[e['completed'] for e in r['episodes']]}")
    for e in r["episodes"]:
        c = e["sim_counts"]
        assert c["rejected_out_of_limits"] == 0 and c["rejected_not_finite"] == 0 and c["limit_violations"] == 0, c


def test_the_student_inpaints_its_chunks_and_stops_on_a_stop_word(tmp_path):
    sim, node, listener, robot, _ = kitchen_action.start(ROOT, tmp_path, checkpoint=STUDENT)
    try:
        log = (tmp_path / "node_000.log").read_text()
        assert "consistency student" in log and "2 steps" in log, log[-2000:]
        listener.reset()
        listener.say_to_node("open the microwave")
        assert listener.spin_until(lambda: len(listener.chunks) >= 6, 60), f"{len(listener.chunks)} chunks"
        later = listener.chunks[1:]
        # The kitchen preset blends by inpainting: every chunk after the first continues the executing one,
        # and meets the stream no harder than the chunk moves within itself.
        assert all(c["frozen_steps"] >= 1 for c in later), [c["frozen_steps"] for c in later]
        worst, within = max(c["seam_rad"] for c in later), max(c["within_rad"] for c in later)
        assert worst <= within, f"seam {worst:.4f} rad larger than the largest step within a chunk ({within:.4f} rad)"
        t_stop = time.monotonic()
        listener.say("please stop")
        assert listener.spin_until(lambda: listener.node_state == "HOLDING", 10), listener.node_state
        listener.spin(3.0)
        held = [q for t, q in robot.commands if t_stop + 1.5 <= t <= t_stop + 3.0]
        assert held and max(max(abs(a - b) for a, b in zip(q, held[0])) for q in held) < 1e-6, "the commands still move after the stop word"
        assert robot.audit.get("limit_violations") == 0, f"the sim's limit audit: {robot.audit}"
        assert robot.audit.get("rejected_out_of_limits", 0) == 0, robot.audit
    finally:
        kitchen_action.stop(sim, node, listener)
