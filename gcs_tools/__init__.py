"""Ground-side tools: flight analysis and figures (and the octo-gcs command)."""
