<?xml version="1.0" encoding="UTF-8"?>
<!-- five_lane's demand: cars and slower vans along the whole chain, entering at its start in
     random lanes. Both types drive SUMO's Krauss model (sigma = driver imperfection) with a
     spread of desired speeds (speedDev) and change lanes by LC2013 (SUMO's default). -->
<routes>
    <vType id="car" length="5" minGap="2" maxSpeed="12" speedFactor="1" speedDev="0.1"
           sigma="0.5" accel="2.6" decel="4.5" tau="1" laneChangeModel="LC2013"/>
    <vType id="van" length="7" minGap="2.5" maxSpeed="9" speedFactor="1" speedDev="0.1"
           sigma="0.5" accel="1.5" decel="4" tau="1.2" laneChangeModel="LC2013"/>
    <route id="chain" edges="approach bend works exit"/>
    <flow id="cars" type="car" route="chain" begin="0" end="1000000" probability="0.2"
          departLane="random" departSpeed="max"/>
    <flow id="vans" type="van" route="chain" begin="0" end="1000000" probability="0.06"
          departLane="random" departSpeed="max"/>
</routes>
