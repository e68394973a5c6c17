# ros2_control for the biped: a controller_manager with a JointTrajectoryController (JTC)
# that accepts gait_server's joint_trajectory stream, plus the gait_server settings that
# stream for it. One params file for both nodes (each reads its own section):
#
#   ros2 run biped_gait gait_server --ros-args --params-file config/gait.yaml \
#     --params-file config/ros2_controllers.yaml \
#     -r joint_trajectory:=/joint_trajectory_controller/joint_trajectory
#   ros2 run controller_manager ros2_control_node --ros-args \
#     --params-file config/ros2_controllers.yaml -r ~/robot_description:=/robot_description
#   ros2 run controller_manager spawner joint_state_broadcaster joint_trajectory_controller
#
# The hardware is the <ros2_control> block of urdf/biped.urdf (published on
# /robot_description by gait_server): mock_components/GenericSystem by default, with a
# position and a velocity command interface per joint; `python -m biped_gait.model.urdf
# --hardware-plugin <your/Plugin>` generates the same URDF for real hardware.
# test/test_jtc_stream.py reads this file: the controller section configures its
# restatement of the JTC's acceptance rules (test/helpers/jtc_rules.py), the gait_server
# section the stream it checks against them.

controller_manager:
  ros__parameters:
    # Any rate works: the JTC interpolates between the stream's points (2 ms apart at
    # gait_server's default 500 Hz); 500 Hz samples each point once.
    update_rate: 500

    joint_state_broadcaster:
      type: joint_state_broadcaster/JointStateBroadcaster

    joint_trajectory_controller:
      type: joint_trajectory_controller/JointTrajectoryController

joint_trajectory_controller:
  ros__parameters:
    # The six joints of the URDF, in biped_gait.model.joints.JOINT_NAMES order.
    joints: [left_hip, left_knee, left_ankle, right_hip, right_knee, right_ankle]
    # Position + velocity: the stream's velocities go straight to the hardware as
    # feed-forward. No effort interface, so the stream must not carry effort
    # (validate_trajectory_msg refuses effort fields without an effort interface).
    command_interfaces: [position, velocity]
    state_interfaces: [position, velocity]
    # Every streamed message ends mid-stride, moving: its last point's velocity is never
    # zero, and the JTC refuses such a message unless this is true.
    allow_nonzero_velocity_at_trajectory_end: true
    allow_partial_joints_goal: false
    allow_integration_in_goal_trajectories: false
    # splines: with positions + velocities the JTC joins the points by cubic Hermite
    # segments (quintic with accelerations), so the command is smooth between the
    # stream's points and for any update_rate; "none" would hold each point's values
    # for a whole period (a staircase).
    interpolation_method: splines
    # A new message arrives every tick and replaces the running trajectory. With
    # open_loop_control the JTC starts each one from the last command, not from the
    # measured state: the command stays continuous and is not dragged back by the
    # tracking error 500 times a second. There is no PID adapter to disable with
    # position + velocity command interfaces, so nothing else changes. (Later
    # ros2_controllers name this interpolate_from_desired_state.)
    open_loop_control: true
    # Hold the current position if the stream stops for 50 ms past the last point
    # received (e.g. gait_server died): the last point still has walking velocity.
    cmd_timeout: 0.05

gait_server:
  ros__parameters:
    # What a position/velocity JTC accepts: no effort (no effort interface). With a
    # position/velocity/acceleration JTC, add accelerations (quintic interpolation).
    stream_fields: [positions, velocities]
    # setpoint: the JTC plays each point at its planned time (gait_server and the
    # controller_manager must share a clock: one machine, or both on /clock with
    # use_sim_time). Use zero when they do not: each message then starts on receipt.
    stamp_mode: setpoint
    # 50 look-ahead points = 100 ms at 500 Hz: a message delivered up to 100 ms late still
    # ends in the future and is accepted (the default 10 points, 20 ms, was refused for
    # late delivery on a loaded machine).
    horizon: 50
