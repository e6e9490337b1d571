# One pruning criterion: python pipelines/prune.py prune=random
criteria: [random]
