"""Benchmarks (``./sf bench``): the transport, the lockstep graph, the in-process grid."""
