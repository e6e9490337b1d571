# @package aircraft.D
# Paper Table 1, D: general aviation, 2 engines, high wing, 3.12 t, 19.8 m span.
description: twin high-wing general aviation
model: DHC6
patches: [drop_io]
mass_kg: 3120
recorder_hz: 20
