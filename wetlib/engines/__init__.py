"""The engines behind one contract (backends.py): the NumPy reference, the compiled
`fast` engine and YADE, with what they share (neighbour lists, the bridge table)."""
