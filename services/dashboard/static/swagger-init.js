// /docs: Swagger UI on the app's own OpenAPI document (a file, not an inline script: the CSP allows no inline code).
"use strict";
document.addEventListener("DOMContentLoaded", () => {
  if (typeof SwaggerUIBundle === "undefined") return; // the CDN is out of reach: /openapi.json still is
  SwaggerUIBundle({ url: "/openapi.json", dom_id: "#swagger-ui", layout: "BaseLayout", deepLinking: true,
    presets: [SwaggerUIBundle.presets.apis, SwaggerUIBundle.SwaggerUIStandalonePreset] });
});
