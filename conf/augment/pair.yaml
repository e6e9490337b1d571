# Two methods: the smoke profile's (all_tile, the paper's table favourite; all_repeat, its text's)
methods: [all_tile, all_repeat]
