"""Optional bridges to third-party RL libraries (each module imports its library on import)."""
