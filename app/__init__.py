"""uavtune's application layer: everything that talks to people or files."""
