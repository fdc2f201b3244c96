# MIT-mode actuator models: the value ranges that map the CAN frame's integers to SI values,
# as set in each vendor's firmware (Mini Cheetah reference firmware; CubeMars AK-series
# manual before V3, whose firmware speaks another protocol). Read by mt_robot.contract.motors;
# selected per joint in robot.yaml. Damiao's MIT mode replies in another layout (docs/can.md).
# p: rad, v: rad/s, kp: N*m/rad, kd: N*m*s/rad, t (torque): N*m.
# Optional column protocol: the CAN protocol family the model speaks (default mit, the MIT
# mode of mt_robot/can/protocol.py; docs/can.md lists the frame layouts).
/**:
  ros__parameters:
    motors:
      AK80-9:  {p_max: 12.5, v_max: 50.0, kp_max: 500.0, kd_max: 5.0, t_max: 18.0}
      AK70-10: {p_max: 12.5, v_max: 50.0, kp_max: 500.0, kd_max: 5.0, t_max: 25.0}
      AK60-6:  {p_max: 12.5, v_max: 45.0, kp_max: 500.0, kd_max: 5.0, t_max: 15.0}
      AK10-9:  {p_max: 12.5, v_max: 50.0, kp_max: 500.0, kd_max: 5.0, t_max: 65.0}
      AK80-64: {p_max: 12.5, v_max: 8.0,  kp_max: 500.0, kd_max: 5.0, t_max: 144.0}
      MiniCheetah: {p_max: 12.5, v_max: 65.0, kp_max: 500.0, kd_max: 5.0, t_max: 18.0}
