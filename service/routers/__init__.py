"""The HTTP routes, one router per concern: settings (game start), analytics (ingest), admin,
dashboard, health. Their dependencies live in `service.deps`; their SQL in `service.store`."""
