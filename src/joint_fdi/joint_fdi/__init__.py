"""FDI on measured signals: limits, observers, parity, isolation, thresholds; nodes/: FDI node."""
