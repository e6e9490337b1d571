# @package flights.B1_cruise
aircraft: B1
condition: high altitude, cruise, autopilot
pilot: autopilot
duration_min: 151
altitude_m: 10700
speed_mps: 245
change_every_s: [120, 300]
altitude_step_m: 300
vs_max_mps: 8
turbulence: {severity: 4, wind_20ft_mps: 15}
