"""fslab."""
