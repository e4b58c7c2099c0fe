"""The GPU side: the context, the device that owns what lives on it, the geometry passes,
the node executor and the Stylizer."""
