# @package _global_
# Default (`make run`): the whole pipeline on a 2-core CPU in <= 20 minutes.
# Changed from the paper: each flight is 12 min instead of 67-327 min, SDI stride 2 s,
# images 64x64 instead of 224x224 (training costs ~71 ms per image at 64^2, ~644 ms at 224^2).
profile: cpu
flights:
  Y_lto: {duration_min: 12}
  B1_cruise: {duration_min: 12}
  B1_free: {duration_min: 12}
  B2_lto: {duration_min: 12}
  D_cruise: {duration_min: 12}
sdi:
  stride_s: 2.0
augment:
  image_size: 64
