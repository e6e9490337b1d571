# @package _global_
# The paper's scale: Table 1 durations (~1,000 min of flight), ~112k SDIs. For a GPU machine.
profile: paper
sdi:
  stride_s: 0.54
