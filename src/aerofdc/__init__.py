"""aerofdc: fault detection and classification of aircraft air-data and inertial sensors."""
