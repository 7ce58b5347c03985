# @package _global_
# DynaMimicGen: DMP per segment, goal re-derived every tick; attempts abort when a held object slips.
adapt:
  name: dmp
datagen:
  abort_on_constraint: true
