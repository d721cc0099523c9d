"""Output formats: a registry of pure exporters (scene in, bytes out)."""
