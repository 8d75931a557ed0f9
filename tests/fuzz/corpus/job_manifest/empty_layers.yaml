format: trunnion-job
version: 1
name: y
frame: y-up
layers: []
