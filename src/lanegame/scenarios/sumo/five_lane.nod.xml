<?xml version="1.0" encoding="UTF-8"?>
<!-- five_lane: a 600 m, 5-lane chain of four edges of different lengths (90, 120, 180, 210 m).
     five_lane.net.xml was generated from this file and five_lane.edg.xml by netconvert with
     no-internal-links, no-turnarounds and offset.disable-normalization set to true (see
     README.txt beside it). -->
<nodes>
    <node id="n0" x="0" y="0"/>
    <node id="n1" x="90" y="0"/>
    <node id="n2" x="210" y="0"/>
    <node id="n3" x="390" y="0"/>
    <node id="n4" x="600" y="0"/>
</nodes>
