"""The study database: engine and transactions, tables, and migrations."""
