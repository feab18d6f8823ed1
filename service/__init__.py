"""Settings, database, repositories, job queue, embedded database and CLI of objectworld."""
