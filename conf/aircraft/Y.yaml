# @package aircraft.Y
# Paper Table 1, Y: large cargo airplane, 4 engines, high wing, 41.0 t, 38.0 m span.
description: large 4-engine high-wing cargo airplane
model: C130
patches: [direct_thrust, drop_io]   # shipped C130 thrusters give no thrust
mass_kg: 41000                      # the model's empty weight is higher: it flies at its floor
recorder_hz: 20
