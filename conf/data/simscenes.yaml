# SimScenes: the embedded default dataset (procedural 6-camera street scenes, exact labels).
# Rendered once into the cache by prepare_data() (in parallel, progress bar), then held in memory.
# Picture of a sample: python -m lara.data.simscenes.mosaic docs/simscenes_mosaic.png
_target_: lara.data.simscenes.SimScenesDataModule
grid: ${grid}
tasks: [vehicle]           # vehicle and/or drivable (order of the bev channels)
image_size: [56, 120]      # [H, W], multiples of 8: a nuScenes 1600 x 900 image resized to width W, top rows cropped
rig: nuscenes              # nuscenes | five_camera (no CAM_BACK) | raised (+0.6 m, 2 deg down) | shifted (+0.5 m x, +0.2 m y)
cameras: null              # null = every camera of the rig (nuScenes order); or a subset, e.g. [CAM_FRONT, CAM_BACK]
num_train: 2000            # fixed training set (samples), rendered once
num_val: 200               # divisible by 2 x batch_size (the DDP tests use 2 processes)
num_test: 200
seed: 0                    # with (split, index) it fixes every sample; splits are disjoint
min_visibility: 1          # 1 = every vehicle in the target; 2 = drop token-1 vehicles (vis > 40 %)
box_raster: centre         # centre (cells whose centre is inside; the measured CPU tables) | lss (the official
                           # nuScenes labels: half a cell shifted, fatter; docs/paper_fidelity.md)
calibration_jitter: true   # per-sample calibration noise, as real cars differ
jitter_rotation_deg: 0.5   # std of yaw, pitch and roll noise (degrees)
jitter_translation_cm: 2.0 # std of the translation noise (cm)
scene: null                # null = defaults of lara.data.simscenes.layout.SceneOptions, or a mapping of its
                           # fields, e.g. {vehicles: [20, 40], placement_range: 80, lightings: [[day, 1.0]]}
# Rendered splits live here, keyed by a hash of every setting above (a cache made with other
# settings is never reused); null = render on the fly in the DataLoader workers.
cache_dir: ${oc.env:LARA_CACHE,${hydra:runtime.cwd}/.cache}/simscenes
render_processes: null     # processes rendering the cache (null = all cores)
batch_size: 4              # per device
total_batch: null          # samples per optimizer step (null: not enforced); reached by gradient accumulation
val_batch_size: null       # null = batch_size
num_workers: 0             # samples come from memory: workers only add start-up time on a laptop
pin_memory: false
