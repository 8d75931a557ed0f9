name: gpio
kinematics:
  type: table-table
  tilt_axis: B
joints:
  x: { min: -100, max: 100, max_velocity: 100, max_acceleration: 1000 }
  y: { min: -100, max: 100, max_velocity: 100, max_acceleration: 1000 }
  z: { min: 0, max: 200, max_velocity: 100, max_acceleration: 1000 }
  b: { min: -90, max: 90, max_velocity: 90, max_acceleration: 900 }
  c: { continuous: true, max_velocity: 90, max_acceleration: 900 }
extruders:
  model: { nozzle_diameter: 0.4 }
board:
  dialect: marlin
gpio:
  estop: { chip: gpiochip0, line: 17, active_low: true }
  psu: { chip: gpiochip0, line: 17 }
  filament_runout: { chip: /dev/gpiochip1, line: 17 }
  board_reset: { chip: gpiochip0, line: 4.5 }
