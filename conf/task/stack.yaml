name: stack
variant: D0
perturb: none
