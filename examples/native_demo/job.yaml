# A small synthetic job: a support loop, then three ring layers whose nozzle axis
# tilts outwards by 0, 10 and 20 degrees. See docs/job-format.md.
format: trunnion-job
version: 1
name: native demo ring
frame: z-up
units: mm
defaults:
  width: 0.5
  height: 0.3
layers:
  - file: support_0.txt
    tool: support
  - file: layer_0.txt
    tool: model
  - file: layer_1.txt
    tool: model
  - { file: layer_2.txt, tool: model, height: 0.3 }
