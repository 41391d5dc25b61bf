"""The report: figures, metrics and the paper's claims, from a sweep's bags."""
