"""Report writers (CSV now; JSON, Markdown, PNG and MCAP join with scale and detect)."""
