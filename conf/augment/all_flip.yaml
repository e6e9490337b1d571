# One inflation method: python pipelines/finetune.py augment=all_flip
methods: [all_flip]
