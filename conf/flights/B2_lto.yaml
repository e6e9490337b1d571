# @package flights.B2_lto
aircraft: B2
condition: low altitude, LTO, manual
pilot: lto
duration_min: 67
altitude_m: 450
start_agl_m: 80
start_gamma_deg: 3
speed_mps: 115                      # clean configuration: no flaps are modelled
stick_noise: 0.02
turbulence: {severity: 3, wind_20ft_mps: 7.5}
