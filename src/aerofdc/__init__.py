"""aerofdc."""
