# herdsim's overrides of BenchMARL's benchmarl/conf/algorithm/mappo.yaml.
# An IndependentNormal policy (not TanhNormal): its deterministic action is the network's mean output, which
# the exported MLPActor reproduces exactly; the env clips actions to its box (+-max_acceleration).
use_tanh_normal: false
entropy_coef: 0.0
lmbda: 0.95
