# nuScenes (real data). Prepare the label cache once, then train:
#   python src/prepare.py data=nuscenes data.dataroot=/path/to/nuscenes data.version=v1.0-trainval grid=setting2
#   python src/train.py  data=nuscenes data.dataroot=/path/to/nuscenes experiment=paper_setting2_vis0
# (train also builds a missing cache itself when auto_prepare is true). See docs/nuscenes.md.
_target_: lara.data.nuscenes.NuScenesDataModule
dataroot: ???              # folder holding v1.0-trainval/ (or v1.0-mini/), samples/, maps/
version: v1.0-trainval     # v1.0-trainval | v1.0-mini
# Label cache folder; null = $LARA_CACHE/<version>/<dataroot name>-<hash of its path>/<grid>[-noemergency], or
# <dataroot>/lara_cache/<version>/<grid>[-noemergency] when LARA_CACHE is unset.
cache_dir: null
splits:                    # official split names, or lists of scene names; null = the version's default
  train: null              # train (v1.0-trainval) | mini_train (v1.0-mini)
  val: null                # val | mini_val
  test: null               # null = the val split (nuScenes test has no public labels)
grid: ${grid}
tasks: [vehicle]           # vehicle and/or drivable
image_size: [224, 480]     # [H, W]: resize to width W, crop the top rows (paper; official LaRa / CVT)
image_method: cv2_reduced  # cv2_reduced (fast, default) | pil_bicubic (official code) | cv2_full
cameras: [CAM_FRONT_LEFT, CAM_FRONT, CAM_FRONT_RIGHT, CAM_BACK_LEFT, CAM_BACK, CAM_BACK_RIGHT]
min_visibility: 1          # 1 = every vehicle (vis > 0 %); 2 = drop token-1 boxes (vis > 40 %, LaRa's rule)
box_raster: lss            # lss (official code: LaRa / Lift-Splat / CVT labels) | centre (cells whose centre is inside)
                           # (lara/data/bev.py; docs/paper_fidelity.md); the default cache dir of centre lacks "-lss"
include_emergency: true    # false = CVT's vehicle class without vehicle.emergency.*
auto_prepare: true         # build a missing label cache in prepare_data() instead of failing
batch_size: 2              # per device (paper: 2 per GPU)
total_batch: null          # samples per optimizer step (null: not enforced); reached by gradient accumulation
val_batch_size: null
num_workers: 4
pin_memory: true
