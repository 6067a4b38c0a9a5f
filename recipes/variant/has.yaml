# @package _global_
# HAS (paper Sec. 3): k = 3, adaptive switch with beta_eta. The defaults of config.yaml.
variant_name: has
