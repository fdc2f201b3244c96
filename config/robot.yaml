# Robot description: geometry, masses, joint limits and actuators of one module. A robot of
# N modules (n_modules, 1..16) is N copies joined by N-1 body yaw + pitch joint pairs.
# docs/sim.md ("Robot model") gives every dimension and why it was chosen. Read and validated
# by mt_robot.contract.description; every node that needs the robot loads this file (parameter
# robot_config) so joint names, counts and limits have one source.
# Units: m, kg, rad, rad/s (REP-103).
/**:
  ros__parameters:
    robot:
      module:
        length: 0.10        # pitch between consecutive body yaw joints, m
        width: 0.12         # m; the legs' hips sit on the sides
        height: 0.04        # m
        mass: 0.30          # kg, body of one module with its lift and yaw servos
        bracket_mass: 0.02  # kg, yaw-to-pitch bracket behind a module (pitch servo housing)
      leg:
        length: 0.10        # hip axis to foot centre, m
        # Stance angle of the leg from vertical, outward (rad): lifting swings the foot up
        # and out, 7.3 cm at the default lift of 0.8 rad (2 R_g L = 6.4 cm at R_g = 0.32),
        # and the feet stand 14 cm out from the midline, wider than the 8 cm hip height.
        sprawl: 0.80
        radius: 0.006       # m
        mass: 0.04          # kg
        foot_radius: 0.012  # m
        foot_mass: 0.01     # kg
        lift_lower: -0.20   # rad; 0 = the sprawled stance pose, positive raises the foot
        lift_upper: 1.20    # rad
        lift_velocity: 10.0 # rad/s
        # Directional compliance: a passive spring joint at the foot lets it fold backward
        # (towards -x) when it meets an obstacle, and stays stiff when the leg pushes.
        compliance_upper: 0.60     # rad, how far the foot may fold back
        compliance_stiffness: 0.5  # N*m/rad, restoring spring
      body_yaw:             # lateral body joint (axis z), the body wave
        lower: -0.80        # rad
        upper: 0.80         # rad
        velocity: 8.0       # rad/s
      body_pitch:           # vertical body joint (axis y), the contact-modulating wave
        lower: -0.60        # rad; positive raises the following module
        upper: 0.60         # rad
        velocity: 8.0       # rad/s
      actuators:
        leg_motor: AK60-6
        yaw_motor: AK70-10
        pitch_motor: AK70-10
        # Joints are split over the buses in description order, in contiguous blocks of at
        # most joints_per_bus; motor ids count from first_motor_id on each bus.
        buses: [can0]
        joints_per_bus: 64  # 4N - 2 = 62 joints for N = 16 fit on one bus
        first_motor_id: 1
