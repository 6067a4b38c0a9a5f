#!/bin/bash
# The eighteenth session's FetchReach 30k table (run from this folder): optim.high_updates_per_frame=0.5
# against the seventeenth session's defaults (0.25), paired seed by seed.
E=../episode_length_session16; F=../family30k_session9; D=../family_drop_session17
python3 ../episode_length_session16/table.py \
  "has, high_updates_per_frame=0.5=hupf05_has_s*.json" \
  "has, 0.25 (session 16-17)=$E/drop_has_s[012].json,$D/drop_has_s[34].json" \
  "has_dynamic, high_updates_per_frame=0.5=hupf05_has_dynamic_s*.json" \
  "has_dynamic, 0.25 (session 16)=$E/drop_has_dynamic_s[02].json,$E/drop_has_dynamic_b_s1.json" \
  "sac (sessions 9, 17)=$F/sac_s[012].json,$D/sac_s[34].json"
