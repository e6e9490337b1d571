# All four pruning criteria; prune=NAME (a file beside this one) picks one.
criteria: [random, l1, l2, taylor]
