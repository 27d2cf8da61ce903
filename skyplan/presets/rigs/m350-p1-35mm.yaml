# DJI Matrice 350 RTK with a Zenmuse P1 (45 MP full frame, 35 mm DL lens).
# Camera: DJI P1 specifications (8192x5460 px, 35.9x24 mm). DJI enums: droneEnumValue 89,
# payloadEnumValue 50 (DJI Cloud API product-support table). Endurance: about 38 min with the
# P1 (DJI's payload/flight-time chart), minus skyplan's reserve.
camera:
  name: zenmuse-p1-35mm
  width_px: 8192
  height_px: 5460
  focal_mm: 35.0
  sensor_width_mm: 35.9
  sensor_height_mm: 24.0
drone:
  model: dji-m350-rtk
  endurance_s: 2280.0
  speed_mps: 5.0
  gimbal_pitch_min_deg: -90.0
  gimbal_pitch_max_deg: 30.0
export:
  dji_drone_enum: 89
  dji_drone_sub_enum: 0
  dji_payload_enum: 50
  dji_payload_position: 0
  # DJI Pilot 2 flies WPML (KMZ) missions on this aircraft; KML/GeoJSON previews beside
  # them. Litchi CSV / QGC .plan / MAVLink WPL stay available through export.formats.
  formats: [dji-wpml, kml, geojson]
