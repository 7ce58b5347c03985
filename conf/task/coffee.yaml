name: coffee
variant: D0
perturb: none
