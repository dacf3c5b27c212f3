"""hullskel HTTP service, SDK and CLI. Computes no geometry: that is worker/."""
