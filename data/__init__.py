"""Built-in scenarios (``scenarios/*.toml``) and small meshes shipped with plumebench."""
