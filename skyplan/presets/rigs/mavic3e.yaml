# DJI Mavic 3 Enterprise (M3E), its 20 MP 4/3 wide camera (24 mm equivalent).
# Camera: DJI M3E specifications (5280x3956 px, 17.3x13.0 mm, 12.29 mm). DJI enums:
# droneEnumValue 77 sub 0, payloadEnumValue 66. Endurance: 45 min max flight time (DJI).
camera:
  name: mavic3e-wide
  width_px: 5280
  height_px: 3956
  focal_mm: 12.29
  sensor_width_mm: 17.3
  sensor_height_mm: 13.0
drone:
  model: dji-mavic-3-enterprise
  endurance_s: 2700.0
  speed_mps: 5.0
  gimbal_pitch_min_deg: -90.0
  gimbal_pitch_max_deg: 30.0
export:
  dji_drone_enum: 77
  dji_drone_sub_enum: 0
  dji_payload_enum: 66
  dji_payload_position: 0
  # DJI Pilot 2 flies WPML (KMZ) missions on this aircraft; KML/GeoJSON previews beside
  # them. Litchi CSV / QGC .plan / MAVLink WPL stay available through export.formats.
  formats: [dji-wpml, kml, geojson]
