# @package _global_
# DynaMimicGen: DMP per segment, goal re-derived every tick; attempts abort when a held object slips.
# adapt.frame: object (the DMP runs in the reference object's frame and follows it rigidly) | world (DynaMimicGen's
# form: it runs in the world frame towards the moving goal, which bends the motion); see docs/differences.md.
adapt:
  name: dmp
  frame: object
datagen:
  abort_on_constraint: true
