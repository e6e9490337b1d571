# @package flights.D_cruise
aircraft: D
condition: high altitude, cruise, autopilot
pilot: autopilot
duration_min: 162
altitude_m: 3500
speed_mps: 70
change_every_s: [120, 300]
altitude_step_m: 300
vs_max_mps: 4
turbulence: {severity: 4, wind_20ft_mps: 15}
