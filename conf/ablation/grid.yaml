# `make ablate`'s grid (aerofdc.studies.ablation): one factor at a time from the base.
# Not part of the pipeline's config: the study reads it and runs the stages with each setting's
# overrides. Results: reports/ablation.md (docs/method.md, "Which settings make the net learn?").

# The base's augmentation method, whatever the profile trains: All_Tile, Table 4's favourite.
base_method: all_tile

# Flight sets, as overrides of the profile; each pins its durations [min] (the profile's own may
# change: the cpu profile flies 4x Table 1). Table 1's durations: conf/flights/<flight>.yaml.
flight_sets:                 # name -> a multiple of Table 1's durations, or minutes per flight
  table1: {times: 1}
  table1x2: {times: 2}
  table1x4: {times: 4}
  48min: {minutes: 48}       # the old cpu profile's flights

# Data settings: name -> a flight set and the stack stage's overrides. The first is the base.
data_settings:
  table1_stride2: {flights: table1, stack: [sdi.stride_s=2.0]}
  table1_stride4: {flights: table1, stack: [sdi.stride_s=4.0]}
  table1_stride1: {flights: table1, stack: [sdi.stride_s=1.0]}
  table1x2_stride2: {flights: table1x2, stack: [sdi.stride_s=2.0]}  # twice the flight minutes
  # as many windows as the base, from two and four times the flight minutes (fault episodes)
  table1x2_stride4: {flights: table1x2, stack: [sdi.stride_s=4.0]}
  table1x4_stride8: {flights: table1x4, stack: [sdi.stride_s=8.0]}
  table1x4_stride2: {flights: table1x4, stack: [sdi.stride_s=2.0]}  # the cpu flights, base stride
  48min_stride4: {flights: 48min, stack: [sdi.stride_s=4.0]}

# Training factors, one Hydra multirun each on the base data: key -> the values other than the
# base's (a value equal to the base's would only find the base's row). `augment` is a Hydra
# group (conf/augment/<name>.yaml).
training_factors:
  augment: [all_repeat]
  model.arch: [vgg16]
  model.dropout: [0.5]
  train.scheduler: [none]
  model.width: [0.0625, 0.25]
  train.epochs: [6, 24]

# Image sizes other than the base's: each trains on a folder `<data>_<size>px` that shares that
# data setting's SDIs and folds and holds index maps of its own.
image_sizes: [64]
