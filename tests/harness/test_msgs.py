"""msg/ is a real ROS 2 interface package: colcon built it (bootstrap) and rclpy can use its classes."""

from rclpy.serialization import deserialize_message, serialize_message


def test_action_chunk_round_trips_through_cdr():
    from builtin_interfaces.msg import Duration
    from playfusion_msgs.msg import ActionChunk

    msg = ActionChunk(
        instruction="open the microwave",
        language_code=17,
        unet_codes=[3, 9, 9, 1],
        joint_names=[f"fr3_joint{i}" for i in range(1, 8)],
        dt=Duration(sec=0, nanosec=100_000_000),
        horizon=16,
        action_horizon=8,
        action_dim=8,
        actions=[0.5] * 128,
        inference_time=Duration(sec=0, nanosec=12_500_000),
    )
    msg.header.stamp.sec = 42
    back = deserialize_message(serialize_message(msg), ActionChunk)
    assert back == msg


def test_policy_status_has_documented_states():
    from playfusion_msgs.msg import PolicyStatus

    states = [
        PolicyStatus.WAITING_FOR_OBSERVATIONS,
        PolicyStatus.WAITING_FOR_INSTRUCTION,
        PolicyStatus.RUNNING,
        PolicyStatus.HOLDING,
        PolicyStatus.STALE_INPUT,
    ]
    assert states == [0, 1, 2, 3, 4]
    fields = PolicyStatus.get_fields_and_field_types()
    for name in ["rejected_images", "rejected_joint_states", "rejected_instructions", "watchdog_holds", "last_error"]:
        assert name in fields
