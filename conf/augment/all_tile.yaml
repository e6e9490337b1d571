# One inflation method: python pipelines/finetune.py augment=all_tile
methods: [all_tile]
