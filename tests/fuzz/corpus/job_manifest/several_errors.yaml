format: gcode
version: 2
name: t
frame: x-up
units: inch
colour: red
defaults: {width: -1, depth: 3}
layers:
  - {file: a.txt, tool: glue}
  - {file: ../b.txt}
  - [1, 2]
  - file: /abs.txt
    speed: 3
