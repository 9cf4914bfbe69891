"""Real robots for the actor: the Zenoh robot adapter, its safety layer, the robot-side wire.

The contract a robot speaks is written down in ``docs/robots.md``. Modules, pure ones first
(none of these imports zenoh, tested):

- ``errors``     RobotUnavailable / EStopped (the actor waits and retries), BadRobotMessage
- ``messages``   the native MessagePack records (camera, odom, cmd) with encode/decode
- ``ros2``       the ROS 2 records (CompressedImage, Image, Odometry, Twist) over rosbags' CDR
- ``keys``       key expressions: native, zenoh-bridge-ros2dds, rmw_zenoh
- ``spec``       RobotSpec (which robot, which wire) and its keys; ``parse_robot_spec``
- ``images``     decode, convert and fit camera images; reject what is unsafe to decode
- ``ordering``   duplicate / late / restarted streams, the robot's clock offset
- ``safety``     watchdog, command rate limit, odometry jump gate, motion confirmation
- ``state``      everything the adapter believes about the robot, fed message by message
- ``kinematics``, ``driver``  the reference driver's motion (``deploy/ops/robot_sim.py``)

and the one that opens sessions: ``adapter`` (``ZenohRobot``), built by ``factory.make_robot``.
"""
