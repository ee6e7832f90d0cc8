"""`playfusion config --json`: the node's resolved configuration, the one source of the harness's topic
names (node_topics.py). The robot-side limit checks keep their own copy of each robot's published limits
(the sim and the stand-in robot measure against the datasheet, not against what the node was told), so
this test holds the two copies equal: a preset that drifts from its robot's datasheet fails here."""

import numpy as np
import pytest
from kitchen.sim_node import PANDA_ACC, PANDA_JERK, PANDA_VEL
from kitchen.world import PANDA_POS
from node_topics import ROOT, resolved_config
from test_node import FR3_POS, FR3_VEL


def limits(preset):
    j = resolved_config(preset=ROOT / "config" / "node" / preset)["limits"]["joints"]
    return {k: np.array([x[k] for x in j]) for k in j[0]}


def test_the_kitchen_preset_enforces_the_limits_the_sim_measures():
    lim = limits("kitchen_sim.yaml")
    np.testing.assert_allclose(np.stack([lim["position_min"], lim["position_max"]], 1), PANDA_POS)
    np.testing.assert_allclose(lim["velocity"], PANDA_VEL)
    np.testing.assert_allclose(lim["acceleration"], PANDA_ACC)
    np.testing.assert_allclose(lim["jerk"], PANDA_JERK)


def test_the_fr3_preset_enforces_the_limits_the_stand_in_robot_measures():
    lim = limits("franka_fr3.yaml")
    np.testing.assert_allclose(np.stack([lim["position_min"], lim["position_max"]], 1), FR3_POS)
    np.testing.assert_allclose(lim["velocity"], FR3_VEL)


def test_topic_names_follow_the_namespace_node_name_and_remaps():
    c = resolved_config(namespace="/lab", node="pf", robot="panda")
    t = c["topics"]
    assert c["node"] == "/lab/pf"
    assert (t["joint_states"], t["instruction"], t["status"]) == ("/lab/joint_states", "/lab/pf/instruction", "/lab/pf/status")
    assert t["joint_trajectory"] == "/lab/panda_arm_controller/joint_trajectory"
    assert (t["clock"], t["diagnostics"]) == ("/clock", "/diagnostics")
    two = resolved_config(cameras=("wrist", "front"))["topics"]["cameras"]
    assert two == {"wrist": "/camera/wrist/image_raw", "front": "/camera/front/image_raw"}


def test_a_bad_preset_is_refused_with_its_reason():
    with pytest.raises(RuntimeError, match="no_such_preset.yaml"):
        resolved_config(preset=ROOT / "config" / "node" / "no_such_preset.yaml")
