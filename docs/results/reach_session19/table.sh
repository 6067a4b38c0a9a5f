#!/bin/bash
# The nineteenth session's FetchReach 30k tables (run from this folder), paired seed by seed with
# the earlier sessions' rows: a floor on the high level's alpha with twice its updates, has_her
# with the cut segment dropped, a decision every 2 env steps (scheduler.k=2) and every 5 (scheduler.k=5).
E=../episode_length_session16; F=../family30k_session9; D=../family_drop_session17; U=../updates_session18
T=../episode_length_session16/table.py
echo "### alpha floor"
python3 $T \
  "has, 0.5, alpha_min_high=0.02=amh02_s*.json" \
  "has, 0.5 (session 18)=$U/hupf05_has_s[234].json" \
  "has, 0.25 (session 16-17)=$E/drop_has_s2.json,$D/drop_has_s[34].json" \
  "sac (sessions 9, 17)=$F/sac_s2.json,$D/sac_s[34].json"
echo; echo "### has_her with drop"
python3 $T \
  "has_her (drop, the default)=drop_has_her_s*.json" \
  "has_her (keep, session 9)=$F/has_her_s*.json" \
  "sac_her (session 9)=$F/sac_her_s*.json"
echo; echo "### k=2"
python3 $T \
  "has, scheduler.k=2=k2_s*.json" \
  "has, k=3 (sessions 16-17)=$E/drop_has_s[012].json,$D/drop_has_s3.json" \
  "sac (sessions 9, 17)=$F/sac_s[012].json,$D/sac_s3.json"
echo; echo "### k=5 (2 seeds)"
python3 $T \
  "has, scheduler.k=5=k5_s*.json" \
  "has, k=3 (session 16)=$E/drop_has_s[01].json" \
  "sac (session 9)=$F/sac_s[01].json"
