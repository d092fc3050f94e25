# Cluster-RTSP (Wong et al., TMech 2020), defaults of the public implementation, with the cluster
# maximum set to the number of tasks as in the HAP paper. Weights: the published 6-DOF weights;
# for other arms proportional to the number of joints from joint i to the flange.
kind: cluster-rtsp
seed_paths: straight
kmax_cluster: null         # null = number of tasks
seed: 0
