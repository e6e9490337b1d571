# One pruning criterion: python pipelines/prune.py prune=l2
criteria: [l2]
