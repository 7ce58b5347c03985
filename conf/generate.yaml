# python generate.py [task=stack|square] [task.variant=D0|D1|D2] [adapt=transform|replay|dmp] [num_demos=N]
#                    [adapt.frame=object|world (dmp only)]
#                    [workers=N] [out=DIR] [resume=true] [keep_failed=true] [datagen.<knob>=...]
# Schema: mgtorch/datagen/config.py (GenerateConfig); unknown keys and out-of-range values fail at start-up.
defaults:
  - generate_schema
  - task: stack
  - adapt: transform
  - _self_

num_demos: 100

hydra:
  run:
    dir: data/hydra/generate/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: data/hydra/generate-multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
