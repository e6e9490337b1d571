# @package _global_
# Seconds: what the tests and CI run end to end. Each flight long enough for one circuit.
profile: smoke
flights:
  Y_lto: {duration_min: 6}
  B1_cruise: {duration_min: 2}
  B1_free: {duration_min: 2}
  B2_lto: {duration_min: 6}
  D_cruise: {duration_min: 2}
sdi:
  stride_s: 5.0
augment:
  image_size: 32
