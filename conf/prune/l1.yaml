# One pruning criterion: python pipelines/prune.py prune=l1
criteria: [l1]
