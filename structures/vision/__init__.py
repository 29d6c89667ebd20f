"""The stereo testbed of Sec. 5.2.1 (Figs. 5.1-5.2), simulated end to end: lab cameras (``cameras``), what they
see (``images``), calibration as a lab does it (``calibration``), marker detection (``detection``), association,
triangulation and the model-based estimator (``tracking``), and the closed loop on the estimate (``feedback``).
One module one job; nothing here draws a GUI or prints."""
