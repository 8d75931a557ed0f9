name: broken
kinematics:
  type: table-table
  tilt_axis: B
  c_axis_point: [0, 0]
joints:
  x: { min: -100, max: 100, max_velocity: 100, max_acceleration: 1000 }
  y: { min: -100, max: 100, max_velocity: fast, max_acceleration: 1000 }
  z: { min: 0, max: 200, max_velocity: 100, max_acceleration: 1000 }
  b: { min: -90, max: 90, max_velocity: 90, max_acceleration: 900 }
  c: { continuous: true, max_velocity: 90, max_acceleration: 900 }
extruders:
  model: { nozzle_diameter: 0.4, filament_diamter: 1.75 }
planning:
  singular_cone: 60
board:
  dialect: marlin
