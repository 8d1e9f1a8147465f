"""Reports from the store: Table 1 and breakdowns (rich tables), figures (PNG), exports."""
