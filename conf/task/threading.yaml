name: threading
variant: D0
perturb: none
