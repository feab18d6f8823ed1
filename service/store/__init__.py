"""Repositories: the only code that talks to pymongo. One module per aggregate."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

from pymongo.database import Database

from migrations.runner import pending
from service.store.blobs import BlobStore
from service.store.cells import CellRepository
from service.store.clusterings import (
    ArtifactRepository,
    ClusteringRepository,
    ParameterSetRepository,
)
from service.store.counters import CounterRepository
from service.store.edges import EdgeRepository
from service.store.features import FeatureCellRepository, FeatureEventRepository
from service.store.frames import FrameRepository
from service.store.graph import SLOTS, GraphStateRepository
from service.store.icp_cache import IcpCacheRepository
from service.store.keyframes import KeyframeRepository
from service.store.keys import ApiKeyRepository
from service.store.labels import LabelRepository
from service.store.locks import LockRepository
from service.store.maps import MapRepository
from service.store.objects import ClassRepository, InstanceRepository
from service.store.planes import PlaneRepository
from service.store.registry import RegistryRepository
from service.store.schedules import ScheduleRepository
from service.store.segments import SegmentRepository
from service.store.shapes import ShapeIndexRepository
from service.store.stats import StatsRepository
from service.store.usage import collection_bytes


class Store:
    """All repositories over one database; build one per process after any fork."""

    def __init__(self, db: Database[dict[str, Any]], *, blob_dir: Path | None = None) -> None:
        self.db = db
        self.slot = 0
        self.graph = GraphStateRepository(db)
        self.artifacts = ArtifactRepository(db)
        self.blobs = BlobStore(db, blob_dir)
        self.cells = CellRepository(db)
        self.classes = ClassRepository(db)
        self.clusterings = ClusteringRepository(db)
        self.counters = CounterRepository(db)
        self.edges = EdgeRepository(db)
        self.feature_cells = FeatureCellRepository(db)
        self.feature_events = FeatureEventRepository(db)
        self.frames = FrameRepository(db)
        self.icp_cache = IcpCacheRepository(db)
        self.instances = InstanceRepository(db)
        self.keyframes = KeyframeRepository(db)
        self.keys = ApiKeyRepository(db)
        self.labels = LabelRepository(db)
        self.locks = LockRepository(db)
        self.maps = MapRepository(db)
        self.parameter_sets = ParameterSetRepository(db)
        self.planes = PlaneRepository(db)
        self.registry = RegistryRepository(db)
        self.schedules = ScheduleRepository(db)
        self.segments = SegmentRepository(db)
        self.shapes = ShapeIndexRepository(db)
        self.stats = StatsRepository(db)

    def at_slot(self, slot: int) -> Store:
        """The same store with segments, instances and classes seen through graph ``slot``."""
        if slot == self.slot:
            return self
        view = copy.copy(self)
        view.slot = slot
        view.segments = SegmentRepository(self.db, SLOTS[slot])
        view.instances = InstanceRepository(self.db, SLOTS[slot])
        view.classes = ClassRepository(self.db, SLOTS[slot])
        return view

    def current(self) -> Store:
        """The store seen through the active graph slot (one read of ``graph_state``)."""
        return self.at_slot(self.graph.active().slot)

    def ping(self) -> None:
        """Raise if the database does not answer."""
        self.db.client.admin.command("ping")

    def pending_migrations(self) -> list[str]:
        """Ids of the migrations not applied to this database yet."""
        return [m.id for m in pending(self.db)]

    def usage(self) -> dict[str, dict[str, int]]:
        """Documents and bytes per collection, GridFS included (``usage.collection_bytes``),
        and of the blob files as ``blob files`` when this store writes them."""
        usage = collection_bytes(self.db)
        files = self.blobs.files_usage()
        if files is not None:
            usage["blob files"] = {**files, "storage_bytes": files["bytes"], "index_bytes": 0}
        return usage
