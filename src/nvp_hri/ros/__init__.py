"""ROS 1 plumbing shared by the ROS backends of every stage.

The backends themselves live beside their stage's interface:

===========================  =================================================================
``camera = "ros"``           :mod:`nvp_hri.perception.cameras.ros` (colour, aligned depth,
                             ``CameraInfo`` topics; ``T_base_cam`` from the cell file or TF)
``camera = "rosbag"``        :mod:`nvp_hri.perception.cameras.rosbag` (the same topics from a
                             ``.bag``, read with ``rosbags``; no ROS install needed)
``pose = "ros"``             :mod:`nvp_hri.posture.ros_skeleton` (a skeleton as JSON on a topic)
``asr = "ros"``              :mod:`nvp_hri.speech.ros_topic` (utterances on a ``std_msgs/String``)
``robot = "ros"``            :mod:`nvp_hri.robots.ros` (``/joint_states`` in, a dense
                             ``JointTrajectory`` out, the gripper's opening on a topic)
RViz markers, TF, events     :mod:`nvp_hri.feedback.ros_markers`
``nvp-hri sim-node``         :mod:`nvp_hri.sim.ros_node` (the simulated cell as ROS nodes)
===========================  =================================================================

Here: :mod:`.runtime` (finding Debian's rospy from the venv, one node per process, roscore) and
:mod:`.convert` (messages <-> numpy, checked).
"""
