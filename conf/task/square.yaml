name: square
variant: D0
perturb: none
