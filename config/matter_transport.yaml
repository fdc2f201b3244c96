# The stack's one params file (ROS 2 parameter-file format), used by
# `matter-transport bringup` and by `ros2 launch matter_transport ...`.
# Every parameter is documented in README.md; each node validates its section at start-up.
/**:
  ros__parameters:
    n_modules: 6          # leg pairs N (1..16)
    robot_config: ""      # robot description file; empty: the installed config/robot.yaml

gait_node:
  ros__parameters:
    rate_hz: 100.0
    autostart: true
    period: 2.0
    body_amplitude: 0.35
    phase_lag: 1.5707963267948966  # pi/2: the same flat-ground speed for N = 3..8 (docs/sim.md)
    body_waves: 0.0
    duty_factor: 0.5
    lift_amplitude: 0.8     # rad: 7.3 cm of foot clearance (2 R_g L = 6.4 cm at R_g = 0.32)
    vertical_amplitude: 0.0 # rad: the CM gait's vertical body wave (0: open-loop gait)
    vertical_phase: 3.141592653589793  # rad: shortens the bacs most (docs/sim.md)
    direction: 1
    leg_phase_offset: 3.141592653589793  # pi: stepping in anti-phase with the body wave (docs/sim.md, Locomotion)
    ramp_time: 1.0
    # Contact feedback on the vertical wave (README.md, "Contact feedback"); off: open loop.
    feedback: false
    feedback_source: contacts       # contacts (contacts/measured) | effort (joint_states)
    feedback_effort_threshold: 0.0  # N*m; 0: the analysis's default threshold
    feedback_gain: 1.0              # rad of A_v per unit of contact-ratio deviation
    feedback_window: 4              # bacs per leg
    feedback_reference: 0.9         # flat-ground contact ratio at A_v = 0 (N = 6)
    feedback_reference_slope: 1.17  # its fall per rad of A_v (0.90 -> 0.55 at 0.3 rad)
    feedback_max_amplitude: 0.3     # rad
    feedback_rate_limit: 0.05       # rad/s
    feedback_timeout: 2.0           # s without contact data: back to vertical_amplitude

# The pybullet bridge (docs/sim.md). Terrain and physics changes apply at ~/reset.
# max_sim_time is left out on purpose: a value here would override bringup's -p.
sim_bridge_node:
  ros__parameters:
    pacing: lockstep               # fast | realtime | lockstep
    wait_for_commander: true       # fast/realtime: clock starts with the first command
    time_step: 0.004166666666666667  # s (1/240)
    control_rate: 240.0            # Hz; commands applied and /clock published
    publish_rate: 60.0             # Hz; joint_states, contacts/measured, odom
    command_rate: 100.0            # Hz; = gait_node rate_hz (lockstep waits for it)
    gait_period: 0.0               # s; 0 = read from gait_parameters
    rugosity: 0.17                 # R_g = std(block heights) / block_size
    block_size: 0.1                # m
    terrain_seed: 0
    terrain_distribution: uniform  # uniform | normal
    terrain_extent: [-1.3, 4.8, -0.8, 0.8]  # m, [x_min, x_max, y_min, y_max]
    start_pad: [-1.3, 0.2, -0.3, 0.3]       # m, flat pad under the robot at the start
    terrain_file: ""               # saved terrain; replaces the terrain parameters above
    friction: 1.0
    tracking_time_constant: 0.02   # s
    knee_damping: 0.001            # N*m*s/rad
    contact_on_force: 0.3          # N
    contact_off_force: 0.1         # N

# The CAN driver, a managed node (docs/can.md): configure, then activate. One buses.<name>
# block per bus of the robot description (robot.yaml actuators.buses).
can_driver_node:
  ros__parameters:
    rate_hz: 150.0          # command frames per actuator per second
    command_timeout: 0.1    # s without joint_commands: hold with damping
    limp_timeout: 1.0       # s without joint_commands: limp
    kp: 20.0                # N*m/rad
    kd: 0.5                 # N*m*s/rad
    limp_kd: 0.0            # N*m*s/rad while limp
    rate_limit: 10.0        # rad/s, fastest setpoint motion
    max_extrapolation: 0.05 # s a command is carried along its velocity past its stamp
    stale_cycles: 5         # cycles without a reply: stale
    probe_timeout: 0.5      # s
    buses:
      can0: {interface: socketcan, channel: can0, bitrate: 1000000, options: ""}

# The MCAP recorder (docs/bags.md). The bag folder is set per run (bringup --record DIR
# passes output:=DIR), so output is left out here.
recorder_node:
  ros__parameters:
    include: ""             # regex of absolute topic names to record; empty: every topic
    exclude: ""             # regex of topic names to skip
    include_hidden: false   # also topics with a part starting with _
    discovery_period: 0.5   # s between graph checks for new topics
    flush_period: 0.5       # s; at most this much is lost to a SIGKILL (max 1.0)
    chunk_size: 1048576     # bytes of uncompressed chunk before it is closed early
    queue_depth: 1000       # messages each subscription buffers
