# Behaviour clone of HAP on bookshelf-sawyer: the pointer policy with the HAP-subspace slot feature,
# trained by the command in assets/policies/bc-sawyer/manifest.json (README: "Learned policies").
kind: policy
path: assets/policies/bc-sawyer
seed_paths: hybrid            # straight within one HAP subspace, roadmap paths otherwise
