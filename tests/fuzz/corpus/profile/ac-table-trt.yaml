# An AC trunnion table: A tilts the trunnion about X and carries the C table. The C axis
# crosses the table plane away from the machine origin, and the A axis lies below the
# table and beside the C axis, so every offset LinuxCNC's xyzac-trt-kins knows is non-zero:
#   x/y/z-rot-point = c_axis_point = (152.4, 101.6, 38.1)
#   y-offset = tilt_axis_point.y - c_axis_point.y = -12.7
#   z-offset = tilt_axis_point.z - c_axis_point.z = -25.4
name: ac-table-trt
description: AC trunnion with offset C and A axes, Marlin board, two extruders

kinematics:
  type: table-table
  tilt_axis: A
  tilt_direction: right-handed
  c_direction: right-handed
  c_axis_point: [152.4, 101.6, 38.1]
  tilt_axis_point: [0, 88.9, 12.7]
  part_origin: [152.4, 101.6, 41.1]

joints:
  x: { min: 0, max: 305, max_velocity: 150, max_acceleration: 2000 }
  y: { min: 0, max: 205, max_velocity: 150, max_acceleration: 2000 }
  z: { min: -40, max: 250, max_velocity: 40, max_acceleration: 500 }
  a: { min: -110, max: 110, max_velocity: 120, max_acceleration: 1200 }
  c: { continuous: true, max_velocity: 180, max_acceleration: 1800 }

extruders:
  model:
    nozzle_diameter: 0.4
    filament_diameter: 1.75
    temperature: 210
    standby_temperature: 170
    retract_length: 1.5
    retract_speed: 40
  support:
    nozzle_diameter: 0.6
    filament_diameter: 1.75
    offset: [36.0, 0.0, 0.0]
    temperature: 195
    standby_temperature: 150
    retract_length: 2.0
    retract_speed: 40

feeds:
  model: 30
  support: 35
  first_layer: 15
  travel: 120

layers:
  min_thickness: 0.25
  max_thickness: 1.0

board:
  dialect: marlin
  port: /dev/ttyACM0
  baud: 250000

gpio:
  estop: { chip: gpiochip0, line: 17, active_low: true }
  board_reset: { chip: gpiochip0, line: 27 }
  psu: { chip: gpiochip0, line: 22 }
  filament_runout: { chip: gpiochip0, line: 23, active_low: true }
