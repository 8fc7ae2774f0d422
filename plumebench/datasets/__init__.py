"""Dataset tools: info, validate, export-grid (glue over the stages)."""
