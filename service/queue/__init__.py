"""The job queue in MongoDB: one ``jobs`` collection, claimed with ``find_one_and_update``."""

from service.queue.jobs import Job, PermanentJobError
from service.queue.manager import JobManager
from service.queue.retry import RetryAt, RetryPolicy

__all__ = ["Job", "JobManager", "PermanentJobError", "RetryAt", "RetryPolicy"]
