# Actor and critic networks: BenchMARL's mlp model (benchmarl/conf/model/layers/mlp.yaml) with these values.
# Tanh and Linear layers only, so the actor maps onto herdsim.controllers.learned.MLPActor exactly.
num_cells: [64, 64]
layer_class: torch.nn.Linear
activation_class: torch.nn.Tanh
activation_kwargs: null
norm_class: null
norm_kwargs: null
