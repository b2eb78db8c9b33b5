#!/bin/bash
# PKU-MARL/HARL's MAPPO on Walker2d 2x3 (its tuned config, unchanged: 10M-step budget,
# so its linear lr decay is the 10M schedule's), env constructor replaced by
# gymnasium-robotics mamujoco_v1 with HARL's observation rule
# (harl/envs/mamujoco/multiagent_mujoco/mujoco_multi.py; the original beside it as
# mujoco_multi_original.py). HARL commit in /work/peers/HARL/HARL_COMMIT.
# Usage: run_harl_walker.sh SEED [STOP_ENV_STEPS]   (stopped once the log passes STOP)
# Every update's train return is in the log; HARL's eval returns in its results dir.
set -uo pipefail
seed=$1; stop=${2:-2000000}
log=/work/peers/harl_walker_seed${seed}.log
cd /work/peers/HARL/examples
. /work/peers/harl-venv/bin/activate
export PYTHONPATH=/work/peers/HARL OMP_NUM_THREADS=1
python train.py --load_config ../tuned_configs/mamujoco/Walker2d-v2-2x3/mappo/config.json \
    --exp_name parity_seed${seed} --cuda False --torch_threads 1 --log_interval 1 \
    --seed "$seed" > "$log" 2>&1 &
pid=$!
while kill -0 $pid 2>/dev/null; do
    sleep 20
    n=$(grep -o "total num timesteps [0-9]*" "$log" | tail -1 | awk '{print $4}')
    if [ -n "$n" ] && [ "$n" -ge "$stop" ]; then
        sleep 5; pkill -TERM -P $pid; kill -TERM $pid; break
    fi
done
wait $pid
echo "stopped at $(grep -o 'total num timesteps [0-9]*' "$log" | tail -1)" >> "$log"
