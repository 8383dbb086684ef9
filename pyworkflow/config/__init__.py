"""Scene files: the schema, loading, checks, and the resource estimate."""
