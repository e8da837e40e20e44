"""LaRa model: attention blocks, image encoder, BEV CNN and the full nn.Module (no Lightning, no Hydra)."""

from lara.model.attention_layers import CrossAttentionBlock, MultiHeadAttention, SelfAttentionBlock
from lara.model.bev_cnn import BevDecoderCNN
from lara.model.image_encoder import ImageEncoder
from lara.model.lara import LaRa

__all__ = ["BevDecoderCNN", "CrossAttentionBlock", "ImageEncoder", "LaRa", "MultiHeadAttention", "SelfAttentionBlock"]
