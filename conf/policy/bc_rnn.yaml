name: bc_rnn
overrides: {}
