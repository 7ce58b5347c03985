name: stack_three
variant: D0
perturb: none
