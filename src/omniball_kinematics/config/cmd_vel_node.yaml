# cmd_vel_node: inverse kinematics, limits and watchdog (DESIGN §1-2).
# `/**:` applies to the node under any name and namespace.
/**:
  ros__parameters:
    roller_radius: 0.025        # m, R: roller radius at the ball contact
    roller_angle: 0.7853981633974483  # rad, α = π/4
    ball_radius: 0.075          # m, r
    max_linear_speed: 3.0       # m/s (Table 1)
    max_linear_accel: 2.0       # m/s², also the deceleration of the watchdog stop;
                                # max_linear_speed / max_linear_accel must be ≤ 5 s
    max_roller_speed: 150.0     # rad/s
    max_yaw_rate: 1.0           # rad/s, limit of the yaw axis (yaw_joint)
    max_yaw_accel: 2.0          # rad/s², also the deceleration of its stop
    cmd_vel_timeout: 0.5        # s, 0 disables the watchdog
    publish_rate: 100.0         # Hz, at least 5; a setpoint each SYNC period (control_rate)
    cmd_vel_type: auto          # auto | twist | twist_stamped
    yaw_joint: ""               # empty: angular.z is reported and ignored; never a roller
    use_intra_process_comms: true  # hand messages to nodes of this process directly
