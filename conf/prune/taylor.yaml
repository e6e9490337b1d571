# One pruning criterion: python pipelines/prune.py prune=taylor
criteria: [taylor]
