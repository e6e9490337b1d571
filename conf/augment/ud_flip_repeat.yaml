# One inflation method: python pipelines/finetune.py augment=ud_flip_repeat
methods: [ud_flip_repeat]
