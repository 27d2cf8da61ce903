# DJI Matrice 30T, its 12 MP 1/2" wide camera (24 mm equivalent).
# Camera: DJI M30T specifications (4000x3000 px, 6.4x4.8 mm, 4.5 mm). DJI enums:
# droneEnumValue 67 sub 1, payloadEnumValue 53. Endurance: 41 min max flight time (DJI).
camera:
  name: m30t-wide
  width_px: 4000
  height_px: 3000
  focal_mm: 4.5
  sensor_width_mm: 6.4
  sensor_height_mm: 4.8
drone:
  model: dji-matrice-30t
  endurance_s: 2460.0
  speed_mps: 5.0
  gimbal_pitch_min_deg: -90.0
  gimbal_pitch_max_deg: 30.0
export:
  dji_drone_enum: 67
  dji_drone_sub_enum: 1
  dji_payload_enum: 53
  dji_payload_position: 0
  # DJI Pilot 2 flies WPML (KMZ) missions on this aircraft; KML/GeoJSON previews beside
  # them. Litchi CSV / QGC .plan / MAVLink WPL stay available through export.formats.
  formats: [dji-wpml, kml, geojson]
