"""Grad-CAM: which part of an SDI the net looks at, scored against the injected fault."""
