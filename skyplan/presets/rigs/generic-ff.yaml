# A generic quadcopter with a full-frame camera: the paper's Sony A7R IV (60 MP) with a 35 mm
# lens, 50 min endurance at 5 m/s (paper §5). In DJI files it is declared as a third-party
# (PSDK, 65534) payload on an M350 RTK airframe. These are skyplan's defaults.
camera:
  name: sony-a7r-iv-35mm
  width_px: 9504
  height_px: 6336
  focal_mm: 35.0
  sensor_width_mm: 35.7
  sensor_height_mm: 23.8
drone:
  model: generic-quad
  endurance_s: 3000.0
  speed_mps: 5.0
  gimbal_pitch_min_deg: -90.0
  gimbal_pitch_max_deg: 30.0
export:
  dji_drone_enum: 89
  dji_drone_sub_enum: 0
  dji_payload_enum: 65534
  dji_payload_position: 0
