# One inflation method: python pipelines/finetune.py augment=all_repeat
methods: [all_repeat]
