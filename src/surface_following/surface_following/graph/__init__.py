"""The graph's contract: topic names, message types and QoS, conversions, lockstep, matching."""
