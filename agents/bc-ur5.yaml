# Behaviour clone of HAP on bookshelf-ur5: the pointer policy with the HAP-subspace slot feature,
# trained by the command in assets/policies/bc-ur5/manifest.json (README: "Learned policies").
kind: policy
path: assets/policies/bc-ur5
seed_paths: roadmap            # roadmap paths seed moves between mapped configurations of one subspace
