# @package flights.Y_lto
aircraft: Y
condition: low altitude, LTO, manual
pilot: lto
duration_min: 295                   # paper Table 1
altitude_m: 300                     # circuit height above ground
start_agl_m: 80                     # starts in the take-off climb (no ground roll)
start_gamma_deg: 3
speed_mps: 75
stick_noise: 0.02
turbulence: {severity: 3, wind_20ft_mps: 7.5}
