"""The model: validated parameters, the force law (NumPy), critical time steps."""
