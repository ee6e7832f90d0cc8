"""Tasks done that no step asked for, counted by the node. The held-out kitchen recording kitchen_0007
(the microwave is opened at 10.1 s, and no other task is completed in its 37.7 s) is replayed in place
of the robot into the node serving the bundled kitchen policy with its completion detector, over DDS
between processes. Told to turn on the light, the node reports the microwave as an unasked task in
PolicyStatus, in /diagnostics and in its log, counted once. Told to open the microwave, it reports none.
A replay is open loop: the recording, not the arm, decides what is done, so the count is the
detector's reading of a known scene."""

import node_process
import pytest
from conftest import BUNDLE, ROOT
from observer import wait_for
from replay_session import ReplaySession

BAG = BUNDLE / "kitchen_0007"
POLICY = ROOT / "config" / "policies" / "kitchen.safetensors"
DETECTOR = ROOT / "config" / "policies" / "kitchen.completion.safetensors"


def replay_with(instruction, tmp_path):
    """Replays the recording on its own clock into the node told `instruction` at its start; returns
    the last status and diagnostics once the replay has ended, and the node's log."""
    session = ReplaySession(POLICY, ROOT / "config" / "node" / "kitchen_sim.yaml", BAG, node_process.fresh_domain(), tmp_path)
    try:
        session.start_node(serve_args=("--completion-detector", DETECTOR))
        wait_for(session.observer.last_status, 60, "the node's status")
        session.start_replay("--clock")
        session.observer.say(instruction)
        assert session.wait_replay(timeout=150) == 0, (tmp_path / "replay_1.log").read_text()[-2000:]
        wait_for(lambda: session.observer.diagnostic_values(), 10, "diagnostics")
        status, diagnostics = session.observer.last_status(), session.observer.diagnostic_values()
        return status, diagnostics, session.node_log_tail(200_000)
    finally:
        session.close()


@pytest.mark.parametrize(
    "instruction, unasked",
    [("turn on the light", 1), ("open the microwave", 0)],
    ids=["light asked, microwave done", "microwave asked and done"],
)
def test_a_task_completed_that_no_step_asked_for_is_counted_in_status_diagnostics_and_log(instruction, unasked, tmp_path):
    status, diagnostics, log = replay_with(instruction, tmp_path)
    assert status.instruction == instruction and status.chunks_planned > 20, (status, log[-3000:])
    assert status.unasked_tasks_completed == unasked == len(status.unasked_tasks), (list(status.unasked_tasks), log[-3000:])
    assert diagnostics["unasked_tasks_completed"] == str(unasked), diagnostics
    if unasked:
        named = status.unasked_tasks[0]
        assert "microwave" in named, f"the unasked task is named by a microwave instruction, not {named!r}"
        assert diagnostics["unasked_tasks"] == named
        assert "completed a task no step asked for" in log and "microwave" in log
    else:
        assert not diagnostics["unasked_tasks"] and "completed a task no step asked for" not in log
