"""The SiamEvent network: AlexNet-BN backbone, cross-correlation head, ``SiamEventNet``. No I/O."""

from siamevent.models.backbone import AlexNetBN
from siamevent.models.head import XCorrHead, cross_correlate
from siamevent.models.siamese import SiamEventNet
from siamevent.models.config import ModelConfig

__all__ = ["AlexNetBN", "ModelConfig", "SiamEventNet", "XCorrHead", "cross_correlate"]
