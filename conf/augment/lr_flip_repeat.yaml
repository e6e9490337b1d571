# One inflation method: python pipelines/finetune.py augment=lr_flip_repeat
methods: [lr_flip_repeat]
