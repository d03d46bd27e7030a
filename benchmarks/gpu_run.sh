#!/usr/bin/env bash
# The GPU measurements, run through the device tool from the repo root with the wheels the GPU
# image lacks carried: `.whl` (gymnax 0.0.9, rejax 0.1.3 and their needs), `.whl_mjx` (mujoco 4.0.1,
# mujoco-mjx 3.17.0 and theirs) and, for walker-training, `.whl_brax` (brax 0.14.2 and its imports); see
# docs/benchmarks.md. Results land in $OUT (default benchmarks/results/gpu).
#
#   SECTIONS="cartpole-throughput cartpole-training" bash benchmarks/gpu_run.sh
#
# Sections run in the order given (default: all below). Each step has its own time limit so that one slow
# step cannot take the rest down. The device tool returns at most 8 files, so the benchmarks write to $RES and
# after each section everything there is packed into $OUT/results.tgz (the log goes to $OUT/gpu_run.log).
set -u
export PYTHONUNBUFFERED=1
OUT=${OUT:-benchmarks/results/gpu}
RES=${RES:-/tmp/gpu_results}
SECTIONS=${SECTIONS:-croprow-profile croprow croprow-physics greenhouse cartpole-throughput cartpole-training aircraft croprow-lidar-test cartpole-training-xla cartpole-variants cartpole-profile cartpole-table tests}
mkdir -p "$OUT" "$RES"
for dir in .whl .whl_mjx .whl_brax; do
  if ls $dir/*.whl >/dev/null 2>&1; then
    python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target /tmp/site \
      $dir/*.whl || { echo "wheel install from $dir failed"; exit 1; }
  fi
done
export PYTHONPATH=$PWD:/tmp/site
TAG=${TAG:-$(python3 -c "import jax; print(jax.devices()[0].device_kind.replace(' ', '_'))")}
step() { local limit=$1; shift; echo "== $*"; timeout "$limit" "$@" || echo "!! rc=$? for: $*"; }
cartpole-throughput() {
  step 80 python3 benchmarks/throughput.py --envs cartpole --batch-sizes 8192,65536,262144 \
    --numpy-max-batch 8192 --out "$RES" --tag "$TAG" --overwrite
}
cartpole-variants() { step ${VARIANT_LIMIT:-100} python3 benchmarks/studies/throughput_variants.py ${VARIANT_SIZES:-262144}; }
cartpole-profile() { step 60 python3 benchmarks/studies/throughput_profile.py 262144 --dump "$RES/hlo"; }
cartpole-training() {
  step ${TRAIN_LIMIT:-200} python3 benchmarks/training.py --algos dqn,ppo --isolate --out "$RES" --tag "$TAG" --overwrite
}
cartpole-training-ppo() {  # the PPO row alone (ours and rejax), for a shorter run
  step 80 python3 benchmarks/training.py --algos ppo --isolate --out "$RES" --tag "$TAG-ppo" --overwrite
}
cartpole-training-xla() {  # the library's compile options against XLA's defaults
  step 60 python3 benchmarks/training.py --algos ppo --peers none --xla none --isolate --out "$RES" \
    --tag "$TAG-xla-defaults" --overwrite
}
cartpole-training-compile() {  # PPO under each candidate compile-option set, then DQN and rejax
  step ${COMPILE_LIMIT:-130} python3 benchmarks/training.py --algos ppo --peers none --isolate --out "$RES" \
    --xla ${XLA_SWEEP:-library,autotune-off,none} --tag "$TAG-compile" --overwrite
  step ${PEER_LIMIT:-110} python3 benchmarks/training.py --algos ${PEER_ALGOS:-ppo,dqn} --isolate --out "$RES" \
    --variants ${VS_VARIANTS:-default} --xla ${XLA_BEST:-library} --tag "$TAG-vs-rejax" --overwrite
}
cartpole-training-threefry() {  # ours with threefry as one CUDA kernel (jax_threefry_gpu_kernel_lowering)
  step ${THREEFRY_LIMIT:-90} python3 benchmarks/training.py --algos ${THREEFRY_ALGOS:-ppo,dqn} --peers none --isolate \
    --threefry-kernel --out "$RES" --tag "$TAG-threefry-kernel" --overwrite
}
cartpole-training-cmdbuf() {  # CUDA graphs for while loops (and ptxas -O0) against the library's options, + rejax
  step ${CMDBUF_LIMIT:-260} python3 benchmarks/training.py --algos ppo,dqn --isolate --out "$RES" \
    --xla ${CMDBUF_XLA:-library,cmdbuf-while,ptxas-o0-while} --tag "$TAG-cmdbuf" --overwrite
}
dqn-sweep() {  # DQN's reliability: its variants on 64 seeds each (one process)
  step ${DQN_SWEEP_LIMIT:-220} python3 benchmarks/training.py --algos dqn --peers none --seeds 64 --out "$RES" \
    --variants ${DQN_VARIANTS:-dqn,dqn-eps05,dqn-lr2e-3,dqn-clip1,dqn-lr2e-3-gamma098} \
    --xla ${DQN_XLA:-library} --tag "$TAG-dqn64" --overwrite
}
dqn-pick() {  # the DQN variant with the most of 64 seeds >= 475 in dqn-sweep; then it, the defaults and rejax on 16
  local best
  best=$(python3 -c "import json,sys; r=[x for x in json.load(open(sys.argv[1]))['rows'] if 'seeds_ge_475' in x]; \
r.sort(key=lambda x: (-x['seeds_ge_475'], x['total_s'])); print(r[0]['variant'])" "$RES/training_$TAG-dqn64.json")
  echo "picked $best"
  step ${DQN_PICK_LIMIT:-200} python3 benchmarks/training.py --algos dqn,ppo --isolate --out "$RES" \
    --variants $(echo "ppo,dqn,$best" | tr ',' '\n' | sort -u | paste -sd,) --tag "$TAG-dqn-pick" --overwrite
}
cartpole-variants-cmdbuf() {  # the packed-state step variant, with XLA's default command buffers, then with loops in them
  export VARIANTS=${VARIANTS:-gymnax,ours,packed-state}
  step ${VARIANT_LIMIT:-100} python3 benchmarks/studies/throughput_variants.py ${VARIANT_SIZES:-262144,65536}
  XLA_FLAGS="--xla_gpu_enable_command_buffer=FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,CUDNN,WHILE,CONDITIONAL" \
    step ${VARIANT_LIMIT:-100} python3 benchmarks/studies/throughput_variants.py ${VARIANT_SIZES:-262144,65536}
}
lidar-blocks() {  # the Pallas LiDAR: its mj_ray tests on the GPU, then the throughput table with the faster mode
  step ${LIDAR_TEST_LIMIT:-150} python3 -m pytest -q -p no:cacheprovider tests/test_croprow.py -k "atomic or mj_ray or tilt"
  local shapes m
  shapes=$(python3 benchmarks/studies/lidar_blocks_sweep.py --best "$RES"/lidar_blocks_sweep_*.json 2>/dev/null)
  m=$(python3 benchmarks/studies/lidar_blocks_sweep.py --best-mode "$RES"/lidar_blocks_sweep_*.json 2>/dev/null)
  m=${m:-tiered}
  echo "== best swept: mode $m, shapes ${shapes:-(module defaults)}"
  local jobs=${BLOCKS_JOBS:-lidar:8192,lidar:8192:atomic,lidar:32768:MODE,env_batch:8192:MODE,env_batch:32768:MODE,env_batch:1024:MODE,env_batch:8192:MODE:planar,mjx_ray:1024,env_batch:8192,env:8192:MODE}
  step ${CROPROW_LIMIT:-300} python3 benchmarks/croprow/throughput.py --out "$RES" --tag "$TAG-pallas" $shapes \
    --jobs ${jobs//MODE/$m}  # MODE: the swept mode
}
lidar-hlo() {  # the LiDAR scan's kernels, output sizes and time (which per-test arrays hit memory)
  local mode
  for mode in ${LIDAR_HLO_MODE:-tiered}; do
    step 90 python3 benchmarks/studies/lidar_hlo.py --n-envs 8192 --lidar $mode --dump "$RES/hlo"
  done
}
lidar-blocks-sweep() {  # the "atomic" kernels' launch shapes beside tiered, each checked against it
  local starts  # SWEEP_STARTS="start spread": episodes started in the row's first 4 m, or anywhere along it
  for starts in ${SWEEP_STARTS:-start}; do
    step ${SWEEP_LIMIT:-150} python3 benchmarks/studies/lidar_blocks_sweep.py --n-envs ${SWEEP_ENVS:-8192} --out "$RES" \
      ${SWEEP_ATOMIC:+--atomic-shapes $SWEEP_ATOMIC} \
      $([ "$starts" = spread ] && echo --spread)
  done
}
training-hlo() { step 90 python3 benchmarks/studies/training_hlo.py --algos ppo,dqn --dump "$RES/hlo"; }
cartpole-table() { step 150 python3 benchmarks/cartpole/table.py --out "$RES" --tag "$TAG" --overwrite; }
aircraft() { step 90 python3 benchmarks/aircraft/capacity.py --out "$RES"; }
aircraft-learned() {  # PPO pilots (corrections to pursuit), 5 seeds in one vmap; then the best one's 10-ms capacity
  step ${AC_LEARNED_LIMIT:-420} python3 benchmarks/aircraft/learned.py --seeds 5 --vmap-seeds \
    --num-envs ${AC_ENVS:-256} --total-steps ${AC_STEPS:-5120000} --time-limit-s ${AC_TRAIN_S:-300} --out "$RES" --tag "$TAG"
  step ${AC_CAPACITY_LIMIT:-150} python3 benchmarks/aircraft/capacity.py --learned "$RES/aircraft_ppo_$TAG" --out "$RES"
}
greenhouse() {
  step ${GH_LIMIT:-200} python3 benchmarks/greenhouse/throughput.py --sizes ${GH_SIZES:-1024 16384 100000 131072} \
    --substeps ${GH_SUBSTEPS:-12} --repeats ${GH_REPEATS:-2} --hlo-stats --out "$RES"
}
croprow() { step ${CROPROW_LIMIT:-200} python3 benchmarks/croprow/throughput.py --out "$RES" ${CROPROW_JOBS:+--jobs $CROPROW_JOBS}; }
croprow-auto() {  # the default LiDAR mode (no keyword) against the explicit "atomic" one, same run
  step ${CROPROW_AUTO_LIMIT:-150} python3 benchmarks/croprow/throughput.py --out "$RES" --tag "$TAG-auto" \
    --jobs ${CROPROW_AUTO_JOBS:-env:32768:auto,env:32768:atomic,env:32768:auto}
}
croprow-profile() {  # the env step split into physics, LiDAR, reset, contact
  step 80 python3 benchmarks/studies/croprow_profile.py --n-envs 8192 --lidar ${CROPROW_LIDAR:-tiered} \
    --json "$RES/croprow_profile_8192.json"
}
croprow-physics() {  # MJX solver/substep variants, physics alone (accuracy is checked on the CPU)
  step ${PHYSICS_LIMIT:-90} python3 benchmarks/studies/croprow_physics_variants.py --out "$RES/croprow_physics_gpu" \
    --n-envs 8192 --skip-accuracy --repeats 5 --variants ${PHYSICS_VARIANTS:-5:4:4,10:4:4,5:3:4,4:4:4}
}
croprow-lidar-test() {  # the LiDAR against MuJoCo's mj_ray on the GPU (TF32 would break it)
  step ${LIDAR_TEST_LIMIT:-90} python3 -m pytest -q -p no:cacheprovider tests/test_croprow.py -k "mj_ray or noise"
}
cartpole-tests() {  # the cartpole and AutoReset contract tests on the GPU (Env.observe's bit-identical read-back)
  step 120 python3 -m pytest -q -p no:cacheprovider tests/test_env_contract.py tests/test_cartpole.py -k "cartpole or autoreset or observe"
}
walker-throughput() {  # the walker's env steps/s against brax's walker2d on its MJX backend, same run
  step ${WALKER_TP_LIMIT:-180} python3 benchmarks/throughput.py --envs walker --batch-sizes ${WALKER_SIZES:-4096,32768} \
    --out "$RES" --tag "$TAG-walker" --overwrite --no-plot
}
walker-solver() {  # the chosen MJX solver settings and their neighbours, timed at GPU batch sizes, with a profile
  step ${WALKER_SOLVER_LIMIT:-200} python3 benchmarks/studies/walker_solver_variants.py --out "$RES/walker_solver_gpu" \
    --n-envs ${WALKER_SIZES:-4096,32768} --profile --repeats 3 \
    --variants ${WALKER_VARIANTS:-5:2,5:2:while,5:2:unroll,6:2,5:2:all,100:50:all:rk4-mjx}
}
walker-tests() {  # the walker against Gymnasium's MuJoCo C env, on the GPU (TF32 matmuls would break it)
  step ${WALKER_TEST_LIMIT:-150} python3 -m pytest -q -p no:cacheprovider tests/test_walker.py -k "one_step or model"
}
walker-training() {  # ours TD3 and DDPG on walker, rejax TD3 and brax SAC on brax walker2d; needs .whl_brax
  step ${WALKER_LIMIT:-590} python3 benchmarks/walker/training.py --out "$RES" --budget-s ${WALKER_BUDGET:-60} \
    ${WALKER_ARGS:-}
}
tdmpc2-planner() {  # TD-MPC2's MPPI plans/s at 1, 256, 4,096 envs for the 1M and 5M models, bf16 and TF32
  step ${PLANNER_LIMIT:-220} python3 benchmarks/walker/tdmpc2_planner.py --presets ${PLANNER_PRESETS:-1M,5M} \
    --dtypes ${PLANNER_DTYPES:-bfloat16,float32} --envs ${PLANNER_ENVS:-1,256,4096} --repeats 5 --out "$RES"
}
tdmpc2-dmc() {  # TD-MPC2 on the Control Suite tasks at 100k agent steps, 3 seeds, beside the official CSVs
  step ${DMC_LIMIT:-590} python3 benchmarks/walker/tdmpc2_dmc.py --envs ${DMC_ENVS:-pendulum-swingup,cartpole-swingup,walker-walk} \
    --seeds 3 --time-limit-s $(( ${DMC_LIMIT:-590} - 20 )) --out "$RES/tdmpc2_dmc" ${DMC_ARGS:-}
}
greenhouse-learned() {  # TD3 growers, 5 seeds at once, evaluated on held-out weather years (humidity term off, on)
  step ${GH_LEARNED_LIMIT:-560} python3 benchmarks/greenhouse/learned.py --seeds 5 --eval-years 8 \
    --humidity-cost ${GH_HUMIDITY:-0 0.4} --time-limit-s ${GH_TRAIN_S:-150} --out "$RES/greenhouse_learned"
}
croprow-learned() {  # TD-MPC2 (LiDAR, ground truth) and PPO (LiDAR) on held-out crop-row fields; transfer, fine-tuning
  step ${CRL_LIMIT:-530} python3 benchmarks/croprow/learned.py --out "$RES/croprow_learned" \
    --runs ${CRL_RUNS:-tdmpc2:croprow-gt,tdmpc2:croprow,ppo:croprow,tdmpc2:croprow:encoder=conv1d,tdmpc2:croprow:obs_proximity=0.0} \
    --time-limit-s ${CRL_TRAIN_S:-50} --chunks ${CRL_CHUNKS:-4} --eval-episodes ${CRL_EPISODES:-100} \
    --eval-max-steps ${CRL_MAX_STEPS:-2400} --eval-settings ${CRL_SETTINGS:-noise:lidar_noise_std=0.02,lidar_dropout=0.05} \
    --finetune-setting ${CRL_FINETUNE:-noise} --finetune-envs tdmpc2:croprow --finetune-steps 50000 ${CRL_ARGS:-}
}
tests() { step 150 python3 -m pytest -q -p no:cacheprovider tests/test_env_contract.py tests/test_rng.py; }
{
  nvidia-smi -L
  python3 -c "import jax, flax, optax; print('jax', jax.__version__, 'flax', flax.__version__, 'optax', optax.__version__, jax.devices())"
  for section in $SECTIONS; do "$section"; tar czf "$OUT/results.tgz" -C "$RES" .; done
} 2>&1 | tee "$OUT/gpu_run.log"
