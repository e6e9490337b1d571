"""Flight logs and the detector that runs a trained net on them."""
