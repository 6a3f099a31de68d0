# The whole omniball suite in one file: every node reads the parameters it declares and
# ignores the rest (DESIGN §1). Used by `make run`, `bringup` and launch/omniball.launch.py.
/**:
  ros__parameters:
    # Geometry, shared by all nodes
    roller_radius: 0.025
    roller_angle: 0.7853981633974483
    ball_radius: 0.075
    # cmd_vel_node
    max_linear_speed: 3.0
    max_linear_accel: 2.0
    max_roller_speed: 150.0
    cmd_vel_timeout: 0.5
    publish_rate: 50.0
    cmd_vel_type: auto
    yaw_joint: ""
