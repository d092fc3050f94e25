# Behaviour clone of HAP on bookshelf-ur5-mobile: the pointer policy with the HAP-subspace slot
# feature, trained by the command in assets/policies/bc-mobile/manifest.json (README: "Learned
# policies").
kind: policy
path: assets/policies/bc-mobile
seed_paths: hybrid            # straight within one HAP subspace, roadmap paths otherwise
