<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription
  fmiVersion="2.0"
  modelName="${model_name}"
  guid="${guid}"
  description="${description}"
  author="heli-sym"
  version="${version}"
  license="MIT (heli-sym); the FMI 2.0 headers in sources/: 2-Clause BSD License (Modelica Association)"
  generationTool="heli-sym ${version}"
  variableNamingConvention="structured"
  numberOfEventIndicators="0">
${interfaces}
  <UnitDefinitions>
${units}
  </UnitDefinitions>
  <LogCategories>
    <Category name="logStatusWarning" description="warnings"/>
    <Category name="logStatusError" description="errors"/>
    <Category name="logAll" description="every FMI call (with loggingOn or fmi2SetDebugLogging)"/>
  </LogCategories>
  <DefaultExperiment startTime="0" stopTime="${stop_time}" stepSize="${step_size}"/>
  <ModelVariables>
${variables}
  </ModelVariables>
  <ModelStructure>
${structure}
  </ModelStructure>
</fmiModelDescription>
