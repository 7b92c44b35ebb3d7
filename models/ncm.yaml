# The NCM baseline's network (NeuralCoMapping's multiplex graph network over agents and frontier
# nodes; htp/src/network.rs): the HTP's widths and layer count, which make the two differ only
# where the paper says they differ. The cloning stages of deploy/local/train-ncm.sh use it.
network:
  architecture: ncm
  # The five node features its shipped file was trained on (not the HTP's wide unexplored
  # fraction, which its observation leaves at 0).
  node_features: 5
