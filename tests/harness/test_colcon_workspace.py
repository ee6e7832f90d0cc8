"""The repository as a colcon workspace (launch_scripts/colcon_build.sh): colcon builds playfusion_msgs and
the node (ament_cargo, colcon-ros-cargo), and a shell that sources ws/install/setup.bash finds both the
way ROS 2 tools do: the ament index lists the packages, `ros2 run playfusion playfusion` resolves to
<prefix>/lib/playfusion/playfusion (ros2cli's rule; ros2cli itself has no PyPI wheel), that executable
runs, and the messages import from the installed workspace rather than from the bootstrap's msg_build."""

import json
import os
import subprocess

SCRIPT = """
source ws/install/setup.bash
python - <<'PY'
import json, os
from ament_index_python.packages import get_package_prefix, get_packages_with_prefixes
import playfusion_msgs.msg
prefix = get_package_prefix("playfusion")
print(json.dumps({"packages": sorted(p for p in get_packages_with_prefixes() if p.startswith("playfusion")),
                  "executable": os.path.join(prefix, "lib", "playfusion", "playfusion"),
                  "msgs_from": playfusion_msgs.msg.__file__}))
PY
"""


def test_colcon_builds_and_installs_the_node_and_its_messages(root):
    env = {k: v for k, v in os.environ.items() if k not in ("AMENT_PREFIX_PATH", "PYTHONPATH", "LD_LIBRARY_PATH", "COLCON_PREFIX_PATH")}
    env["PATH"] = f"{root / '.venv' / 'bin'}:{env['PATH']}"
    build = subprocess.run(
        ["bash", "launch_scripts/colcon_build.sh"], cwd=root, env=dict(os.environ), capture_output=True, text=True, timeout=1200
    )
    assert build.returncode == 0, build.stdout[-3000:] + build.stderr[-3000:]
    assert "2 packages finished" in build.stdout, build.stdout[-2000:]
    found = subprocess.run(["bash", "-c", SCRIPT], cwd=root, env=env, capture_output=True, text=True, timeout=120)
    assert found.returncode == 0, found.stderr[-3000:]
    info = json.loads(found.stdout.strip().splitlines()[-1])
    assert info["packages"] == ["playfusion", "playfusion_msgs"], info
    assert info["executable"] == str(root / "ws" / "install" / "playfusion" / "lib" / "playfusion" / "playfusion"), info
    assert str(root / "ws" / "install") in info["msgs_from"], info
    helped = subprocess.run([info["executable"], "serve", "--help"], env=env, capture_output=True, text=True, timeout=60)
    assert helped.returncode == 0 and "--checkpoint" in helped.stdout, helped.stderr[-2000:]
