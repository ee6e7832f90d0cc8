"""The policy node's topic names as the node resolves them (src/ros/topics.rs, src/ros/ros_args.rs):
relative names under its namespace, private ones (`~/`) under its name, absolute ones as they are. The
harness names the node's topics only through this, so a test of a renamed or namespaced node only
says which name and namespace it started the node with."""


def resolve(name, namespace="/", node="playfusion"):
    """`joint_states` -> `/NS/joint_states`, `~/status` -> `/NS/NODE/status`, `/clock` unchanged."""
    ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
    if name.startswith("/"):
        return name
    if name.startswith("~"):
        return f"{ns}/{node}/{name[1:].lstrip('/')}".rstrip("/")
    return f"{ns}/{name}"


class NodeTopics:
    def __init__(self, namespace="/", node="playfusion", robot="fr3", cameras=1):
        r = lambda n: resolve(n, namespace, node)  # noqa: E731
        self.joint_states = r("joint_states")
        self.camera = r("camera/image_raw") if cameras == 1 else None
        self.instruction = r("~/instruction")
        self.joint_command = r("~/joint_command")
        self.gripper_command = r("~/gripper_command")
        self.action_chunk = r("~/action_chunk")
        self.status = r("~/status")
        self.joint_trajectory = r(f"{robot}_arm_controller/joint_trajectory")
        self.diagnostics = "/diagnostics"
        self.clock = "/clock"
        self.node = r("~")

    def camera_of(self, name, namespace="/", node="playfusion"):
        """A camera's topic in a model with several cameras."""
        return resolve(f"camera/{name}/image_raw", namespace, node)
