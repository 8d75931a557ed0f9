# The BC-table printer of the original curved-layer motion-planning tool
# (MultiAxis_3DP_MotionPlanning, Tianyu Zhang, 2020). B tilts the table about Y, C turns it
# about Z; both axes pass through the table origin and the part sits 40.5 mm above it:
#   machine tip = Ry(B) * Rz(C) * (p + (0, 0, 40.5))
# Feeds, temperature, retraction and priming are those of its G-code for model_1.
name: bc-table-reference
description: BC-table 5-axis FDM printer of the Reinforced FDM motion-planning tool

kinematics:
  type: table-table
  tilt_axis: B
  tilt_direction: right-handed
  c_direction: right-handed
  c_axis_point: [0, 0, 0]
  tilt_axis_point: [0, 0, 0]
  part_origin: [0, 0, 40.5]

joints:
  x: { min: -200, max: 200, max_velocity: 100, max_acceleration: 1500 }
  y: { min: -200, max: 200, max_velocity: 100, max_acceleration: 1500 }
  z: { min: -60, max: 230, max_velocity: 100, max_acceleration: 1500 }
  b: { min: -100, max: 100, max_velocity: 90, max_acceleration: 1350 }
  c: { continuous: true, max_velocity: 90, max_acceleration: 1350 }

extruders:
  model:
    nozzle_diameter: 0.4
    filament_diameter: 1.75
    temperature: 205
    retract_length: 6
    retract_speed: 80
    prime_length: 9
    max_volumetric_flow: 20
  support:
    nozzle_diameter: 0.4
    filament_diameter: 1.75
    offset: [0, 0, 0]
    temperature: 215
    standby_temperature: 150
    retract_length: 6
    retract_speed: 80
    prime_length: 9
    max_volumetric_flow: 20

feeds:
  model: 25
  support: 25
  first_layer: 25
  travel: 87.5

layers:
  min_thickness: 0.3
  max_thickness: 1.2

planning:
  singular_cone: 6
  max_normal_deviation: 6
  tip_tolerance: 0.01
  travel_clearance: 5
  # The research jobs print some support layers nearly sideways: in bunnyHead this head's
  # 45-degree cone would brush the support layer below at 10 waypoints; another axis within
  # 6 degrees clears 4 of them, none clears the other 6. Plan them and list them in the report
  # rather than refuse the job.
  on_head_collision: warn

# The head as the original tool models it (DataSet/Sorce/CNCmodel/extruderHead.obj, mm, tip at
# the origin, axis +Z): a cone with its apex at the tip, radius = height (45 deg half angle) up
# to 20 mm, then a 20 mm radius cylinder up to 30 mm. Here the bare nozzle below 2 mm is 0.5 mm
# in radius; above it the 45 deg cone (2 mm at 2 mm) goes on to 30 mm, which over-covers the
# mesh's cylinder top (30 mm instead of 20 mm radius at the top): conservative.
head:
  shape: cone
  nozzle_length: 2
  nozzle_radius: 0.5
  radius: 2
  half_angle: 45
  height: 30

board:
  dialect: marlin
  port: /dev/ttyACM0
  baud: 115200
