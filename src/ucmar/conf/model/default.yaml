hidden: 64
conv_channels: 16
encoder: cnn
message_dim: 64
recurrent: null
quantiles: 16
centralised_critic: false
