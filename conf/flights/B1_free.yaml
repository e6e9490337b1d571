# @package flights.B1_free
aircraft: B1
condition: low altitude, free flight, manual
pilot: manual
duration_min: 327
altitude_m: 2000
speed_mps: 150
max_bank_deg: 30
stick_noise: 0.02
turbulence: {severity: 3, wind_20ft_mps: 10}
