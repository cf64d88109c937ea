"""Python side of uwb_novelty_ekf: the autoencoder definition and export, training,
simulation and evaluation tools. The filter itself is C++ only (the core library)."""
