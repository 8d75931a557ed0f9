# A planar three-axis printer with two nozzles on one carriage (grblHAL board).
name: cartesian
description: Planar 3-axis printer, dual nozzle, grblHAL board

kinematics:
  type: cartesian

joints:
  x: { min: 0, max: 250, max_velocity: 250, max_acceleration: 3000 }
  y: { min: 0, max: 210, max_velocity: 250, max_acceleration: 3000 }
  z: { min: 0, max: 210, max_velocity: 12, max_acceleration: 200 }

extruders:
  model:
    nozzle_diameter: 0.4
    filament_diameter: 1.75
    temperature: 210
    retract_length: 0.8
    retract_speed: 35
  support:
    nozzle_diameter: 0.4
    filament_diameter: 1.75
    offset: [18, 0, 0]
    temperature: 220
    standby_temperature: 170

feeds:
  model: 60
  support: 50
  first_layer: 25
  travel: 200

layers:
  min_thickness: 0.1
  max_thickness: 0.3

planning:
  singular_cone: 0
  max_normal_deviation: 0

board:
  dialect: grblhal
  port: /dev/ttyUSB0
  baud: 115200
