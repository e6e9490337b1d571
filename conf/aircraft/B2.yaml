# @package aircraft.B2
# Paper Table 1, B2: passenger aircraft, 2 turbo engines, low wing, 44.6 t, 35.8 m span.
# The paper's B2 data is a real flight; here it is simulated.
description: 2-engine low-wing airliner
model: "737"
patches: [drop_io]                  # the shipped 737 opens network sockets
mass_kg: 44600
recorder_hz: 30                     # paper: 30 Hz for B2
