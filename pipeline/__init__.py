"""histact: muscle activations from motion capture, corrected for muscle history.

The pipeline package holds data I/O (:mod:`histact.io`), the model engine and the stage
functions; the command line is :mod:`histact.cli`.
"""

__version__ = "0.1.0"
