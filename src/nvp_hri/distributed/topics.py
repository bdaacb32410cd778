"""The topics the nodes share, their ROS 2 types and QoS (one table, so every node agrees).

Images and camera info are ``realsense2_camera``'s names; the JSON topics (``std_msgs/msg/String``)
carry what has no standard ROS 2 type: the operator's skeletons, utterances, Γ, plans, the robot's
state and results, the loop's events. Positions are metres in the robot's base frame unless a
message says ``"frame": "camera"`` (the colour camera's optical frame).
"""

from __future__ import annotations

from dataclasses import dataclass

from . import wire

BASE_FRAME = "base_link"
OPTICAL_FRAME = "camera_color_optical_frame"


@dataclass(frozen=True)
class Topic:
    name: str
    typename: str
    qos: str = wire.QOS_RELIABLE


COLOR = Topic("/camera/color/image_raw", "sensor_msgs/msg/Image", wire.QOS_SENSOR)
DEPTH = Topic("/camera/aligned_depth_to_color/image_raw", "sensor_msgs/msg/Image", wire.QOS_SENSOR)
CAMERA_INFO = Topic("/camera/color/camera_info", "sensor_msgs/msg/CameraInfo", wire.QOS_SENSOR)
TF_STATIC = Topic("/tf_static", "tf2_msgs/msg/TFMessage", wire.QOS_LATCHED)
#: {"stamp": s, "people": [skeleton, ...]} — what the posture node saw in the frame of that stamp
#: (the simulated operator: the person the simulator plays).
SKELETONS = Topic("/nvp_hri/skeletons", "std_msgs/msg/String")
#: {"text": ..., "duration_s": ...} — each when its speaker stopped speaking.
UTTERANCE = Topic("/nvp_hri/utterance", "std_msgs/msg/String")
#: The interaction loop's events, {"kind", "t", "data"} (the operator view's and RViz's feed).
EVENTS = Topic("/nvp_hri/events", "std_msgs/msg/String")
#: {"scene_id", "stamp", "scene": Γ} — the scene a command is planned on.
SCENE = Topic("/nvp_hri/scene", "std_msgs/msg/String")
#: {"id", "scene_id", "plan": Plan, "start": RobotState} — a request to the robot node.
PLAN = Topic("/nvp_hri/plan", "std_msgs/msg/String")
#: {"command": "stop" | "resume"}.
ROBOT_COMMAND = Topic("/nvp_hri/robot_command", "std_msgs/msg/String")
#: {"tcp", "yaw_deg", "tilt_deg", "quat", "held", "busy", "holding_still": why or null, "stamp"}.
ROBOT_STATE = Topic("/nvp_hri/robot_state", "std_msgs/msg/String")
#: {"id", "ok", "refused": why or null, "result": ExecutionResult} — the answer to a plan.
EXECUTION = Topic("/nvp_hri/execution", "std_msgs/msg/String")
#: {"id", "stamp": the camera frame's stamp, "exclude_boxes": [[min, max], ...]} — segment that frame.
SEGMENT_REQUEST = Topic("/nvp_hri/segmentation/request", "std_msgs/msg/String")
#: {"id", "masks": n, "table_height", "segment_ms", "error"} — the perception node's answer.
SEGMENT_RESULT = Topic("/nvp_hri/segmentation/result", "std_msgs/msg/String")
#: The answer's masks: one 8UC1 image, mask k's rows bit-packed (numpy packbits) in rows k·H … (k+1)·H − 1,
#: ``header.frame_id`` the request id.
SEGMENT_MASKS = Topic("/nvp_hri/segmentation/masks", "sensor_msgs/msg/Image")
#: {"joints": [6 rad], "bodies": [[id, x, y, z, qx, qy, qz, qw], ...], "held_body"} — the simulated
#: world as the robot node's arm left it, for the other nodes' copies of it (simulation only).
SIM_WORLD = Topic("/nvp_hri/sim/world", "std_msgs/msg/String")
JOINT_STATES = Topic("/joint_states", "sensor_msgs/msg/JointState", wire.QOS_SENSOR)
MARKERS = Topic("/nvp_hri/markers", "visualization_msgs/msg/MarkerArray")

NODE_NAMES = {"camera": "nvp_hri_camera", "posture": "nvp_hri_posture", "speech": "nvp_hri_speech",
              "perception": "nvp_hri_perception", "planner": "nvp_hri_planner", "robot": "nvp_hri_robot",
              "view": "nvp_hri_view"}
