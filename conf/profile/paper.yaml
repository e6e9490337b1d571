# @package _global_
# The paper's scale: Table 1 durations (~1,000 min of flight), ~112k SDIs. For a GPU machine.
profile: paper
sdi:
  stride_s: 0.54
train:
  precision: auto       # bf16-mixed on a GPU with bf16 units, fp32 elsewhere (bf16 is 10-130x slower on these CPUs)
  channels_last: true
gradcam:
  windows_per_class: 50
