# The default model: every value is a default of ModelConfig (ucmar/config/schema.py).
# d=64, a CNN + MLP encoder with 16 conv channels, messages of 64, no recurrent core,
# K=16 quantiles, a decentralised critic.
