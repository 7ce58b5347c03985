name: bc
overrides: {}
