"""HTTP layer: thin routers per resource."""
