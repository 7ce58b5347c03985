name: nut_assembly
variant: D0
perturb: none
