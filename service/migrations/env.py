"""Alembic environment: the URL comes from the config the service builds (db.alembic_config)."""

from __future__ import annotations

from alembic import context
from sqlalchemy import create_engine, pool

from service.tables import Base

config = context.config
url = config.get_main_option("sqlalchemy.url")
assert url, "no sqlalchemy.url"
connectable = create_engine(url, poolclass=pool.NullPool)
with connectable.connect() as connection:
    context.configure(connection=connection, target_metadata=Base.metadata, render_as_batch=True)
    with context.begin_transaction():
        context.run_migrations()
