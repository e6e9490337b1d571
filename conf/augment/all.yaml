# All seven inflation methods of the paper's Section 4.1 (see src/aerofdc/data/augment.py).
# `augment=NAME` (a file beside this one) picks one method instead.
methods: [all_tile, all_repeat, all_flip, lr_flip_tile, lr_flip_repeat, ud_flip_tile, ud_flip_repeat]
