"""`workbench run --rerun / --rerun-save`: the whole run in one Rerun recording."""

from __future__ import annotations

import json
from pathlib import Path

from .config import RunConfig
from .layout import Layout, run_key


class RunRecording:
    """--rerun / --rerun-save: the whole run in one recording, logged from each stage's artifacts
    when it is done or found done (so a resumed run's recording is whole too): the dataset's
    episodes under `dataset/`, pretraining and policy losses under `losses/`, each policy's
    rollouts (cameras, sensor traces, state, action, phases) under `rollouts/<condition>_s<seed>/`,
    and the final tables and plots under `results`."""

    JPEG_QUALITY = 85               # camera frames JPEG-compressed: a tenth of the raw size

    def __init__(self, cfg: RunConfig, layout: Layout):
        import rerun as rr
        import rerun.blueprint as rrb

        from ..data.rerun_log import episode_views, spawn_viewer
        self.rr, self.layout = rr, layout
        self.rec = rr.RecordingStream("workbench-run")
        tabs = [episode_views(prefix="dataset", name="dataset"),
                rrb.Vertical(rrb.TimeSeriesView(origin="losses/pretrain", name="pretraining InfoNCE (per epoch)"),
                             rrb.TimeSeriesView(origin="losses/policy", name="policy loss (25-step mean)"),
                             name="losses")]
        tabs += [episode_views(policy=False, prefix=f"rollouts/{run_key(c, s)}", name=f"rollouts {c} s{s}")
                 for s in cfg.seed_list for c in cfg.ordered]
        tabs.append(rrb.TextDocumentView(origin="results", name="results"))
        layout = rrb.Blueprint(rrb.Tabs(*tabs))
        if cfg.rerun_save is not None:
            Path(cfg.rerun_save).parent.mkdir(parents=True, exist_ok=True)
            self.rec.save(str(cfg.rerun_save), default_blueprint=layout)
        if cfg.rerun:
            spawn_viewer(self.rec, default_blueprint=layout)

    def _episodes(self, root: Path, prefix: str) -> None:
        from ..data.bag import read_bag
        from ..data.dataset import Episode, find_bags
        from ..data.rerun_log import RerunLogger, log_recorded_episode
        logger = RerunLogger(rec=self.rec, prefix=prefix, jpeg_quality=self.JPEG_QUALITY)
        for k, bag in enumerate(find_bags(root)):
            d = read_bag(bag, images=True)          # not through the dataset cache: no native-size copy on disk
            ep = Episode(bag, d.record, d.state, d.action, d.joints, d.step_ns, d.sensors, d.images, d.image_sizes)
            logger.log_text(f"{ep.name}: seed {ep.record.get('seed')}, {ep.length} steps, success "
                            f"{ep.record.get('success')}, contact onset {ep.contact_onset}")
            log_recorded_episode(logger, k, ep)
        logger.close()

    def dataset(self, root: Path) -> None:
        self._episodes(root, "dataset")

    def after(self, stage) -> None:
        """Log what a stage (done or found done) left: its dataset, curve or rollouts."""
        rr, lay = self.rr, self.layout
        kind, name, seed = stage.kind, stage.subject, stage.seed
        if kind == "collect" and name != "probe":          # the held-out probe episodes are not logged
            self.dataset(lay.data)
        elif kind == "pretrain":
            curve = json.loads((lay.pretrain(name, seed) / "curve.json").read_text()) \
                if (lay.pretrain(name, seed) / "curve.json").is_file() else []
            for row in curve:
                self.rec.set_time("epoch", sequence=row["epoch"])
                for part in ("train", "val"):
                    if row.get(f"{part}_loss") is not None:
                        self.rec.log(f"losses/pretrain/{run_key(name, seed)}/{part}", rr.Scalars(row[f"{part}_loss"]))
        elif kind == "train":
            path = lay.policy(name, seed) / "curve.json"
            curve = json.loads(path.read_text()) if path.is_file() else {"steps": []}
            for row in curve["steps"]:
                self.rec.set_time("train_step", sequence=row["step"])
                self.rec.log(f"losses/policy/{run_key(name, seed)}", rr.Scalars(row["loss"]))
        elif kind == "eval":
            self._episodes(lay.rollouts(name, seed), f"rollouts/{run_key(name, seed)}")
        self.rec.reset_time()

    def results(self, out: Path) -> None:
        rr = self.rr
        self.rec.log("results", rr.TextDocument((out / "results.md").read_text(), media_type=rr.MediaType.MARKDOWN),
                     static=True)
        for png in sorted((out / "plots").glob("*.png")):
            self.rec.log(f"plots/{png.stem}", rr.EncodedImage(path=png), static=True)

    def close(self) -> None:
        self.rec.flush()
        self.rec.disconnect()
