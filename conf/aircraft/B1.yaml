# @package aircraft.B1
# Paper Table 1, B1: large passenger aircraft, 4 turbo engines, low wing, 174 t, 59.6 m span.
description: large 4-engine low-wing airliner
model: B747
patches: [drop_io]
mass_kg: 174000                     # below the 747 model's empty weight: it flies at its floor
recorder_hz: 20                     # paper: 20 Hz for B1
