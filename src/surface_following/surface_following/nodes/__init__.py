"""The four nodes of the graph, one module each in the Jazzy ``main`` shape, and their ``main``."""
