# B tilts the print head about its pivot, 77.36 mm above the nozzle tip; C turns the table.
# X Y Z place the tip as it would be with B at zero.
name: head-table
description: Tilting head (B, 77.36 mm pivot to tip) over a rotary C table, RepRapFirmware

kinematics:
  type: head-table
  tilt_axis: B
  tool_length: 77.36
  c_axis_point: [150, 150, 0]
  part_origin: [150, 150, 2]

joints:
  x: { min: -20, max: 320, max_velocity: 200, max_acceleration: 3000 }
  y: { min: -20, max: 320, max_velocity: 200, max_acceleration: 3000 }
  z: { min: -80, max: 300, max_velocity: 30, max_acceleration: 400 }
  b: { min: -60, max: 60, max_velocity: 90, max_acceleration: 900 }
  c: { continuous: true, max_velocity: 180, max_acceleration: 1800 }

extruders:
  model:
    nozzle_diameter: 0.4
    filament_diameter: 1.75
    temperature: 215
    retract_length: 1.0
    retract_speed: 35
  support:
    nozzle_diameter: 0.4
    filament_diameter: 1.75
    offset: [0, 24.5, 0]
    temperature: 200
    standby_temperature: 160

feeds:
  model: 30
  support: 30
  first_layer: 20
  travel: 150

board:
  dialect: reprapfirmware
  port: /dev/ttyACM0
  baud: 115200

gpio:
  estop: { chip: gpiochip0, line: 5, active_low: true }
