# One inflation method: python pipelines/finetune.py augment=lr_flip_tile
methods: [lr_flip_tile]
