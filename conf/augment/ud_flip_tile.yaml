# One inflation method: python pipelines/finetune.py augment=ud_flip_tile
methods: [ud_flip_tile]
