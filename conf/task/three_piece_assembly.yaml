name: three_piece_assembly
variant: D0
perturb: none
